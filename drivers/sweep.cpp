// sweep: runs a study of shear-cell cases and writes one results table.
//
//   sweep SWEEP.toml --out DIR [--jobs N] [--threads T]            (one machine)
//   mpirun -n R sweep_mpi SWEEP.toml --out DIR [--jobs N]          (across nodes, shared DIR)
//
// A sweep file holds a [base] table of shear_cell keys and [[set]] tables; in a set, a key is a
// value, a list of values, or a range {from, to, count, log}; a set expands to every combination
// of its lists. Each case runs in DIR/cases/<set>_<k>/ as `shear_cell case.toml`. Resuming is by
// what is on disk: a case with summary.json is finished and skipped, one with checkpoint.bin
// continues with `shear_cell --restart`, any other starts afresh. SIGINT/SIGTERM reach the running
// cases, which checkpoint; the sweep then writes the table and exits with 128 + signal.
//
// Under MPI (sweep_mpi), rank 0 hands out cases one at a time as a rank's slot frees (dynamic
// assignment: a slow case holds only its own slot) and runs cases itself between requests.
#include "core/error.hpp"

#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <fcntl.h>
#include <filesystem>
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <spawn.h>
#include <sstream>
#include <sys/wait.h>
#include <thread>
#include <toml++/toml.h>
#include <unistd.h>
#ifdef DEM_SWEEP_MPI
#include <mpi.h>
#endif

extern char** environ;

namespace {
namespace fs = std::filesystem;
using dem::InputError;
using json = nlohmann::json;

struct Case {
  std::string id, set;
  toml::table keys;                     // base merged with this case's values
  std::vector<std::string> varied_keys; // keys the set gives (for the table's columns)
};

// The values a set gives one key: a scalar, a list, or a range {from, to, count, log}.
toml::array values_of(const toml::node& node, const std::string& where) {
  toml::array out;
  auto scalar = [&](const toml::node& n) {
    if (!(n.is_number() || n.is_boolean() || n.is_string()))
      throw InputError(where + ": values must be numbers, booleans or strings");
    n.visit([&](const auto& v) { out.push_back(v); });
  };
  if (const auto* arr = node.as_array()) {
    if (arr->empty()) throw InputError(where + " = [] has no values; allowed: a non-empty list");
    for (const auto& n : *arr)
      scalar(n);
  } else if (const auto* range = node.as_table()) {
    for (const auto& [k, v] : *range)
      if (k != "from" && k != "to" && k != "count" && k != "log")
        throw InputError(fmt::format(
            "{}: unknown key '{}' in a range; allowed: from, to, count, log", where, k.str()));
    const auto from = (*range)["from"].value<double>(), to = (*range)["to"].value<double>();
    const auto count = (*range)["count"].value<std::int64_t>();
    const bool log = (*range)["log"].value_or(false);
    if (!from || !to) throw InputError(where + ": a range needs numbers 'from' and 'to'");
    if (!count || *count < 1 || *count > 10000)
      throw InputError(fmt::format("{}.count = {} is not allowed; allowed: an integer 1..10000",
                                   where, count ? *count : 0));
    if (log && !(*from > 0 && *to > 0))
      throw InputError(fmt::format("{}: from = {}, to = {} with log = true; allowed: both > 0",
                                   where, *from, *to));
    for (std::int64_t k = 0; k < *count; ++k) {
      const double f = *count == 1 ? 0.0 : double(k) / double(*count - 1);
      out.push_back(log ? *from * std::pow(*to / *from, f) : *from + (*to - *from) * f);
    }
  } else {
    scalar(node);
  }
  return out;
}

std::vector<Case> expand(const toml::table& root, const std::string& file) {
  for (const auto& [k, v] : root)
    if (k != "base" && k != "set")
      throw InputError(
          fmt::format("{}: unknown key '{}'; allowed: [base], [[set]]", file, k.str()));
  toml::table base;
  if (const auto* b = root["base"].as_table()) base = *b;
  const auto* sets = root["set"].as_array();
  if (!sets || sets->empty() || !sets->is_array_of_tables())
    throw InputError(file + ": no [[set]] tables; a sweep needs at least one");
  std::vector<Case> cases;
  std::vector<std::string> names;
  for (std::size_t s = 0; s < sets->size(); ++s) {
    const auto& set = *(*sets)[s].as_table();
    const auto name = set["name"].value<std::string>();
    const std::string where = fmt::format("{}: [[set]] #{}", file, s + 1);
    if (!name || name->empty() ||
        name->find_first_not_of(
            "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-") !=
            std::string::npos)
      throw InputError(where + ": name must be given, of letters, digits, '_', '.', '-'");
    if (std::find(names.begin(), names.end(), *name) != names.end())
      throw InputError(
          fmt::format("{}: name = '{}' is used twice; allowed: unique names", where, *name));
    names.push_back(*name);
    // The set's keys over the base's, then the Cartesian product of every list and range (a
    // list in [base] applies to every set that does not give the key), in sorted key order.
    toml::table merged = base;
    for (const auto& [k, node] : set)
      if (k != "name") node.visit([&](const auto& x) { merged.insert_or_assign(k, x); });
    std::vector<Case> partial{{"", *name, {}, {}}};
    for (const auto& [k, node] : merged) {
      const std::string key(k.str());
      const auto values = values_of(node, where + "." + key);
      const bool varied = set.contains(key) || values.size() > 1;
      std::vector<Case> next;
      for (const auto& c : partial)
        for (const auto& v : values) {
          Case d = c;
          v.visit([&](const auto& x) { d.keys.insert_or_assign(key, x); });
          if (varied) d.varied_keys.push_back(key);
          next.push_back(std::move(d));
        }
      partial = std::move(next);
    }
    for (std::size_t k = 0; k < partial.size(); ++k) {
      partial[k].id = fmt::format("{}_{:03d}", *name, k);
      cases.push_back(std::move(partial[k]));
    }
  }
  return cases;
}

// A scalar case value as a done case's row writes it (a case without a summary yet): strings
// bare, numbers to 10 digits, so one column reads the same in every row.
std::string value_text(const toml::node& node) {
  if (const auto* t = node.as_string()) return t->get();
  if (const auto* x = node.as_floating_point()) return fmt::format("{:.10g}", x->get());
  return node.visit([](const auto& v) {
    std::stringstream t;
    t << v;
    return t.str();
  });
}

std::string toml_text(const toml::table& t) {
  std::stringstream s;
  s << t << "\n";
  return s.str();
}

std::string read_text(const fs::path& f) {
  std::stringstream s;
  s << std::ifstream(f).rdbuf();
  return s.str();
}

enum class State { fresh, restart, finished, failed };

State state_of(const fs::path& dir) {
  if (fs::exists(dir / "summary.json")) return State::finished;
  if (fs::exists(dir / "exit_code")) return State::failed;
  if (fs::exists(dir / "checkpoint.bin")) return State::restart;
  return State::fresh;
}

volatile std::sig_atomic_t stop_signal = 0;
extern "C" void on_stop_signal(int sig) { stop_signal = sig; }

// Starts shear_cell for one case, its output into the case's log.txt.
pid_t start_case(const fs::path& binary, const fs::path& dir, int threads) {
  std::vector<std::string> args{binary.string()};
  if (state_of(dir) == State::restart)
    args.insert(args.end(), {"--restart", dir.string()});
  else
    args.insert(args.end(), {(dir / "case.toml").string(), "--out", dir.string()});
  std::vector<char*> argv;
  for (auto& a : args)
    argv.push_back(a.data());
  argv.push_back(nullptr);
  std::vector<std::string> env_text;
  for (char** e = environ; *e; ++e)
    if (std::string_view(*e).rfind("OMP_NUM_THREADS=", 0) != 0) env_text.emplace_back(*e);
  env_text.push_back(fmt::format("OMP_NUM_THREADS={}", threads));
  std::vector<char*> envp;
  for (auto& e : env_text)
    envp.push_back(e.data());
  envp.push_back(nullptr);
  posix_spawn_file_actions_t io;
  posix_spawn_file_actions_init(&io);
  const std::string log = (dir / "log.txt").string();
  posix_spawn_file_actions_addopen(&io, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&io, 1, 2);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, binary.c_str(), &io, nullptr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&io);
  if (rc != 0) throw std::runtime_error(fmt::format("cannot start {}: {}", binary.string(), rc));
  return pid;
}

// Records how a case ended: a normal failure (bad physics, watchdog) is kept, so a resumed sweep
// does not retry it; an interruption (signal, or the 128 + signal exit after a checkpoint) is not.
void record_end(const fs::path& dir, int status) {
  if (WIFEXITED(status) && WEXITSTATUS(status) != 0 && WEXITSTATUS(status) < 128)
    std::ofstream(dir / "exit_code") << WEXITSTATUS(status) << "\n";
}

// One results row per case from its summary.json, in the order of the sweep file.
void write_table(const fs::path& out, const std::vector<Case>& cases) {
  std::vector<std::string> params{"model",         "precision",  "viscosity",
                                  "normal_stress", "wall_speed", "particles"};
  // A set's dt is not a parameter column: the dt column at the end holds the dt each case ran
  // with (the set's, or under dt = 0 the stable step it chose).
  for (const auto& c : cases)
    for (const auto& k : c.varied_keys)
      if (k != "dt" && std::find(params.begin(), params.end(), k) == params.end())
        params.push_back(k);
  const std::vector<std::string> measured{
      "I_c",       "I_v", "I_s",   "mu_eff", "phi",   "phi_NR", "Z_c",       "F",
      "T_g",       "tau", "tau_c", "tau_v",  "sigma", "h",      "gamma_dot", "gamma_dot_bulk",
      "profile_r2"};
  std::vector<std::string> header{"case", "set", "status"};
  header.insert(header.end(), params.begin(), params.end());
  for (const auto& m : measured)
    header.insert(header.end(), {m, m + "_err"});
  header.insert(header.end(), {"steady", "steady_from_strain", "dt", "steps", "wall_time_s"});
  const fs::path tmp = out / "results.csv.tmp";
  std::ofstream csv(tmp);
  csv << fmt::format("{}\n", fmt::join(header, ","));
  // A statistic that could not be formed (too few samples) is null in summary.json, nan here.
  auto number = [](const json& v) {
    return v.is_number() ? fmt::format("{:.10g}", v.get<double>()) : std::string("nan");
  };
  for (const auto& c : cases) {
    const fs::path dir = out / "cases" / c.id;
    const State st = state_of(dir);
    std::vector<std::string> row{c.id, c.set,
                                 st == State::finished ? "done"
                                 : st == State::failed ? "failed"
                                                       : "pending"};
    json s;
    if (st == State::finished) s = json::parse(std::ifstream(dir / "summary.json"));
    for (const auto& p : params) {
      if (s.is_null()) {
        const auto* node = c.keys.get(p);
        row.push_back(node ? value_text(*node) : "");
        continue;
      }
      const auto& v = s["parameters"][p];
      row.push_back(v.is_string() ? v.get<std::string>() : number(v));
    }
    for (const auto& m : measured) {
      if (s.is_null() || !s.contains(m)) {
        row.insert(row.end(), {"", ""});
        continue;
      }
      row.push_back(number(s[m]["mean"]));
      row.push_back(number(s[m]["stderr"]));
    }
    for (const char* k : {"steady", "steady_from_strain", "dt", "steps", "wall_time_s"}) {
      // A case without a summary (failed, pending) shows the dt its set gives, if any.
      const auto* given = std::string(k) == "dt" ? c.keys.get("dt") : nullptr;
      row.push_back(s.is_null()         ? (given ? value_text(*given) : "")
                    : s[k].is_boolean() ? (s[k].get<bool>() ? "true" : "false")
                                        : number(s[k]));
    }
    csv << fmt::format("{}\n", fmt::join(row, ","));
  }
  csv.close();
  fs::rename(tmp, out / "results.csv");
}

struct Runner {
  fs::path out, binary;
  int jobs = 1, threads = 1;
  const std::vector<Case>* cases = nullptr;
  std::map<pid_t, std::size_t> running; // child pid -> case index
  std::size_t done = 0, total = 0;
  std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now();

  void start(std::size_t k) {
    const auto& c = (*cases)[k];
    const fs::path dir = out / "cases" / c.id;
    const bool restart = state_of(dir) == State::restart;
    running[start_case(binary, dir, threads)] = k;
    fmt::print("sweep: {} {} ({} running)\n", restart ? "resuming" : "starting", c.id,
               running.size());
  }
  // Reaps finished children; returns how many ended.
  int reap(bool block) {
    int ended = 0;
    for (;;) {
      int status = 0;
      const pid_t pid = waitpid(-1, &status, block && ended == 0 ? 0 : WNOHANG);
      if (pid <= 0) break;
      const auto it = running.find(pid);
      if (it == running.end()) continue;
      const auto& c = (*cases)[it->second];
      const fs::path dir = out / "cases" / c.id;
      record_end(dir, status);
      ++done, ++ended;
      const double el =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
      if (fs::exists(dir / "summary.json")) {
        const auto s = json::parse(std::ifstream(dir / "summary.json"));
        // A mean that could not be formed is null in summary.json.
        const auto mean = [&](const char* key) {
          const auto& v = s[key]["mean"];
          return v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN();
        };
        fmt::print("sweep: finished {}: mu_eff {:.4f} phi {:.4f} I_c {:.3g} I_v {:.3g} in {:.0f} s "
                   "[{}/{} cases, {:.0f} s]\n",
                   c.id, mean("mu_eff"), mean("phi"), mean("I_c"), mean("I_v"),
                   s["wall_time_s"].get<double>(), done, total, el);
      } else {
        fmt::print("sweep: {} {} (see {})\n", state_of(dir) == State::failed ? "failed" : "stopped",
                   c.id, (dir / "log.txt").string());
      }
      running.erase(it);
    }
    return ended;
  }
  void forward(int sig) {
    for (const auto& [pid, k] : running)
      kill(pid, sig);
  }
};

int run_sweep(int argc, char** argv) {
  CLI::App app{"sweep: run a study of shear-cell cases and write one results table"};
  std::string file, out_dir, binary;
  int jobs = 0, threads = 1;
  app.add_option("sweep_file", file, "sweep file (TOML: [base] and [[set]] tables)")->required();
  app.add_option("--out", out_dir, "output directory (cases/ and results.csv)")->required();
  app.add_option("--jobs", jobs, "cases run at once per process (default: cores / threads)");
  app.add_option("--threads", threads, "OpenMP threads per case (default 1)");
  app.add_option("--binary", binary, "the shear_cell binary (default: beside this one)");
  bool dry_run = false;
  app.add_flag("--dry-run", dry_run, "check every case and list them; run and write nothing");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  int rank = 0, ranks = 1;
#ifdef DEM_SWEEP_MPI
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &ranks);
#endif
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  if (threads < 1 || threads > 1024)
    throw InputError(fmt::format("--threads = {} is not allowed; allowed: 1..1024", threads));
  if (jobs == 0) jobs = std::max(1, int(std::thread::hardware_concurrency()) / threads);
  if (jobs < 1 || jobs > 1024)
    throw InputError(fmt::format("--jobs = {} is not allowed; allowed: 1..1024", jobs));
  const fs::path out = out_dir;
  const fs::path bin = binary.empty()
                           ? fs::read_symlink("/proc/self/exe").parent_path() / "shear_cell"
                           : fs::path(binary);
  if (!fs::exists(bin)) throw InputError(fmt::format("--binary {} does not exist", bin.string()));
  toml::table root;
  try {
    root = toml::parse_file(file);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}: {} (line {})", file, e.description(), e.source().begin.line));
  }
  const auto cases = expand(root, file);

  // Rank 0 checks each new case with shear_cell --check, so a bad key stops the sweep before
  // anything runs or is written, then prepares the case directories. A case run before with
  // other keys is not touched.
  std::vector<std::size_t> todo;
  if (rank == 0) {
    const fs::path probe = fs::temp_directory_path() / fmt::format("sweep_check_{}.toml", getpid());
    for (const auto& c : cases) {
      const fs::path dir = out / "cases" / c.id;
      const std::string text = toml_text(c.keys);
      if (fs::exists(dir / "case.toml")) {
        if (read_text(dir / "case.toml") != text)
          throw InputError(fmt::format(
              "case {} in {} was run with other keys than the sweep file now gives; use a new "
              "--out or remove {}",
              c.id, out.string(), dir.string()));
        continue;
      }
      std::ofstream(probe) << text;
      const std::string check = fmt::format("'{}' '{}' --check > '{}.txt' 2>&1", bin.string(),
                                            probe.string(), probe.string());
      const bool valid = std::system(check.c_str()) == 0;
      const std::string message = read_text(probe.string() + ".txt");
      fs::remove(probe), fs::remove(probe.string() + ".txt");
      if (!valid) {
        // The check names the probe file it read; the user knows the case by the sweep file.
        std::string said = message;
        for (auto at = said.find(probe.string()); at != std::string::npos;
             at = said.find(probe.string(), at + file.size()))
          said.replace(at, probe.string().size(), file);
        throw InputError(fmt::format("case {} (set {}): {}", c.id, c.set, said));
      }
    }
    if (dry_run) {
      for (const auto& c : cases) {
        std::vector<std::string> given;
        for (const auto& k : c.varied_keys)
          given.push_back(fmt::format("{} = {}", k, value_text(*c.keys.get(k))));
        fmt::print("{:<24} {}\n", c.id, fmt::join(given, ", "));
      }
      fmt::print("sweep: {} cases, all valid\n", cases.size());
      return 0;
    }
    for (std::size_t k = 0; k < cases.size(); ++k) {
      const fs::path dir = out / "cases" / cases[k].id;
      if (!fs::exists(dir / "case.toml")) {
        fs::create_directories(dir);
        std::ofstream(dir / "case.toml") << toml_text(cases[k].keys);
      }
      const State st = state_of(dir);
      if (st == State::fresh || st == State::restart) todo.push_back(k);
    }
    fmt::print("sweep: {} cases, {} finished or failed before, {} to run on {} rank(s) x {} "
               "job(s) x {} thread(s)\n",
               cases.size(), cases.size() - todo.size(), todo.size(), ranks, jobs, threads);
  }

  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
  Runner r;
  r.out = out, r.binary = bin, r.jobs = jobs, r.threads = threads, r.cases = &cases;
  r.total = todo.size();
#ifdef DEM_SWEEP_MPI
  unsigned long long total = r.total; // every rank reports progress against the whole sweep
  MPI_Bcast(&total, 1, MPI_UNSIGNED_LONG_LONG, 0, MPI_COMM_WORLD);
  r.total = total;
#endif
  bool forwarded = false;
  auto check_signal = [&] {
    if (stop_signal && !forwarded) {
      fmt::print("sweep: signal {}: stopping the running cases at their next step (they "
                 "checkpoint)\n",
                 int(stop_signal));
      r.forward(stop_signal), forwarded = true;
    }
  };
  if (rank == 0) {
    std::size_t next = 0;
    int workers_left = ranks - 1;
    for (;;) {
      check_signal();
      while (!stop_signal && int(r.running.size()) < jobs && next < todo.size())
        r.start(todo[next++]);
#ifdef DEM_SWEEP_MPI
      // A request is 0 (a slot is free: send a case, or -1 when none is left) or 1 (leaving).
      for (int flag = 1; flag;) {
        MPI_Status status;
        MPI_Iprobe(MPI_ANY_SOURCE, 1, MPI_COMM_WORLD, &flag, &status);
        if (!flag) break;
        int request = 0;
        MPI_Recv(&request, 1, MPI_INT, status.MPI_SOURCE, 1, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        if (request == 1) {
          --workers_left;
          continue;
        }
        long long k = -1;
        if (!stop_signal && next < todo.size()) k = (long long)todo[next++];
        if (k < 0) --workers_left;
        MPI_Send(&k, 1, MPI_LONG_LONG, status.MPI_SOURCE, 2, MPI_COMM_WORLD);
      }
#endif
      r.reap(false);
      if (r.running.empty() && (next >= todo.size() || stop_signal) && workers_left == 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
#ifdef DEM_SWEEP_MPI
  else {
    bool told_to_stop = false;
    for (;;) {
      check_signal();
      if (stop_signal && !told_to_stop) {
        int leaving = 1;
        MPI_Send(&leaving, 1, MPI_INT, 0, 1, MPI_COMM_WORLD);
        told_to_stop = true;
      }
      while (!told_to_stop && int(r.running.size()) < jobs) {
        int request = 0;
        long long k = -1;
        MPI_Send(&request, 1, MPI_INT, 0, 1, MPI_COMM_WORLD);
        MPI_Recv(&k, 1, MPI_LONG_LONG, 0, 2, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        if (k < 0)
          told_to_stop = true;
        else
          r.start(std::size_t(k));
      }
      r.reap(false);
      if (told_to_stop && r.running.empty()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  MPI_Barrier(MPI_COMM_WORLD);
#endif
  if (rank != 0) return stop_signal ? 128 + int(stop_signal) : 0;
  write_table(out, cases);
  std::size_t failed = 0, pending = 0;
  for (const auto& c : cases) {
    const State st = state_of(out / "cases" / c.id);
    failed += st == State::failed, pending += st == State::fresh || st == State::restart;
  }
  fmt::print("sweep: table {} ({} cases: {} done, {} failed, {} pending)\n",
             (out / "results.csv").string(), cases.size(), cases.size() - failed - pending, failed,
             pending);
  if (stop_signal) {
    fmt::print("sweep: interrupted; run the same command again to resume\n");
    return 128 + int(stop_signal);
  }
  return failed ? 3 : 0;
}
} // namespace

int main(int argc, char** argv) {
#ifdef DEM_SWEEP_MPI
  MPI_Init(&argc, &argv);
#endif
  int code = 0;
  try {
    code = run_sweep(argc, argv);
  } catch (const InputError& e) {
    fmt::print(stderr, "sweep: error: {}\n", e.what());
    code = 2;
  } catch (const std::exception& e) {
    fmt::print(stderr, "sweep: stopped: {}\n", e.what());
    code = 3;
  }
#ifdef DEM_SWEEP_MPI
  if (code == 2) MPI_Abort(MPI_COMM_WORLD, code);
  MPI_Finalize();
#endif
  return code;
}
