// collide SCENE.toml --out DIR: small validation scenes and users' own scenes of a few particles.
// Writes DIR/trajectory.csv (t,id,x,y,z,vx,vy,vz,wx,wy,wz) and DIR/contacts.csv
// (t,i,j,overlap,fn,ft,channel) every output_interval, plus the first and the last state.
// collide --restart DIR continues a run from DIR/checkpoint.bin (written every
// [run] checkpoint_interval and on SIGINT/SIGTERM); the result is bit-identical to an unbroken run.
#include "case_input.hpp"
#include "core/contacts.hpp"
#include "core/engine.hpp"
#include "core/io/checkpoint.hpp"
#include <CLI/CLI.hpp>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <variant>

using namespace dem;
namespace fs = std::filesystem;

namespace {

struct Output {
  std::FILE* traj = nullptr;
  std::FILE* contacts = nullptr;
  ~Output() {
    if (traj) std::fclose(traj);
    if (contacts) std::fclose(contacts);
  }
};

template <class E>
void write_state(const E& e, Output& out) {
  const auto& p = e.particles;
  std::vector<std::size_t> by_id(p.size());
  for (std::size_t k = 0; k < p.size(); ++k)
    by_id[std::size_t(p.id[k])] = k;
  for (std::size_t id = 0; id < p.size(); ++id) {
    const auto k = by_id[id];
    fmt::print(out.traj,
               "{:.9g},{},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g}\n", e.time,
               id, p.x[k], p.y[k], p.z[k], p.vx[k], p.vy[k], p.vz[k], p.wx[k], p.wy[k], p.wz[k]);
  }
  for_each_interaction(e, [&](const auto& r) {
    const auto lo = r.plane ? r.a_id : std::min(r.a_id, r.b_id);
    const auto hi = r.plane ? r.b_id : std::max(r.a_id, r.b_id);
    fmt::print(out.contacts, "{:.9g},{},{},{:.9g},{:.9g},{:.9g},{}\n", e.time, lo, hi, r.overlap,
               r.normal_force(), r.tangential_force(),
               E::model_type::channel_names[std::size_t(r.channel)]);
  });
}

volatile std::sig_atomic_t stop_signal = 0;
extern "C" void on_stop_signal(int sig) { stop_signal = sig; }

// What a restart needs beyond the engine: the scene itself (so a restart cannot pair a
// checkpoint with another scene) and how far the CSV files had been written.
struct RunText {
  std::string scene;
  io::CheckpointReader* restart = nullptr;
};

template <class T, class Model>
int simulate(const toml::table& root, Model model, const fs::path& dir, const RunText& run_text) {
  using namespace dem::input;
  Engine<T, Model> e(std::move(model));
  const auto mats = materials(root);
  const auto& run = *root["run"].as_table();
  e.dt = T(number(run, "[run]", "dt"));
  const double duration = number(run, "[run]", "duration");
  const double interval = number(run, "[run]", "output_interval");
  const double checkpoint_interval = number(run, "[run]", "checkpoint_interval", 0.0);
  if (!(duration > 0)) reject("[run] duration", duration, "> 0 s");
  // A run shorter than half a step would round to no step at all.
  if (e.dt > 0 && !(duration >= 0.5 * double(e.dt))) // dt itself: checked at setup
    reject("[run] duration", duration,
           fmt::format(">= dt / 2 = {:g} s (at least one step)", 0.5 * double(e.dt)));
  if (!(interval > 0)) reject("[run] output_interval", interval, "> 0 s");
  if (!(checkpoint_interval >= 0))
    reject("[run] checkpoint_interval", checkpoint_interval, ">= 0 s (0: only on a signal)");
  e.skin = T(number(run, "[run]", "skin", -1.0));
  e.prune_margin_of_skin = T(number(run, "[run]", "prune_margin_of_skin", 0.25));
  const auto g = vec3(run, "[run]", "gravity", std::array<double, 3>{0, 0, 0});
  e.gravity = {T(g[0]), T(g[1]), T(g[2])};
  if constexpr (LinearDamping<Model>) {
    const auto& lub = *root["lubrication"].as_table();
    e.damping_scheme = lubrication_integrator(lub, "[lubrication]");
    e.far_field = far_field<T>(lub, "[lubrication]", double(e.model.max_gap()));
    if (!e.far_field.empty())
      refuse_far_field(e, {fmt::format("[lubrication] far_every = {}", e.far_field[0].every),
                           "far_every = 1", "a [lubrication] table with viscosity > 0",
                           "[lubrication] integrator", "[run] prune_margin_of_skin"});
  }

  const auto* parts = array_of_tables(root, "particle");
  if (!parts || parts->empty()) throw InputError("the scene has no [[particle]]");
  std::array<double, 3> lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  double r_max = 0;
  for (std::size_t k = 0; k < parts->size(); ++k) {
    const auto& t = *(*parts)[k].as_table();
    const std::string where = fmt::format("[[particle]] #{}", k + 1);
    check_keys(t, where, {"material", "radius", "position", "velocity", "angular_velocity"});
    const int mat = material_index(mats, text(t, where, "material", mats[0].name), where);
    const double r = number(t, where, "radius");
    if (!(r > 0)) reject(where + " radius", r, "> 0 m");
    const auto x = vec3(t, where, "position");
    const auto v = vec3(t, where, "velocity", std::array<double, 3>{0, 0, 0});
    const auto w = vec3(t, where, "angular_velocity", std::array<double, 3>{0, 0, 0});
    const auto s = e.particles.add(T(x[0]), T(x[1]), T(x[2]), T(r),
                                   T(mats[std::size_t(mat)].density), index_t<T>(mat));
    e.particles.vx[s] = T(v[0]), e.particles.vy[s] = T(v[1]), e.particles.vz[s] = T(v[2]);
    e.particles.wx[s] = T(w[0]), e.particles.wy[s] = T(w[1]), e.particles.wz[s] = T(w[2]);
    for (int a = 0; a < 3; ++a)
      lo[a] = std::min(lo[a], x[a]), hi[a] = std::max(hi[a], x[a]);
    r_max = std::max(r_max, r);
  }
  if (const auto* planes = array_of_tables(root, "plane"))
    for (std::size_t k = 0; k < planes->size(); ++k) {
      const auto& t = *(*planes)[k].as_table();
      const std::string where = fmt::format("[[plane]] #{}", k + 1);
      check_keys(t, where, {"material", "point", "normal"});
      const auto pt = vec3(t, where, "point"), nr = vec3(t, where, "normal");
      const double len = std::hypot(nr[0], nr[1], nr[2]);
      if (!(len > 0)) throw InputError(where + ": normal must be a non-zero vector");
      Plane<T> pl;
      for (int a = 0; a < 3; ++a)
        pl.point[a] = T(pt[a]), pl.normal[a] = T(nr[a] / len);
      pl.material = material_index(mats, text(t, where, "material", mats[0].name), where);
      e.planes.push_back(pl);
    }
  if (const auto* box = root["box"].as_table()) {
    check_keys(*box, "[box]", {"lower", "upper", "periodic"});
    const auto l = vec3(*box, "[box]", "lower"), u = vec3(*box, "[box]", "upper");
    for (int a = 0; a < 3; ++a) {
      if (!(u[a] > l[a]))
        throw InputError(
            fmt::format("[box] upper[{}] = {} must exceed lower[{}] = {}", a, u[a], a, l[a]));
      e.box.lower[a] = T(l[a]), e.box.upper[a] = T(u[a]);
    }
    const auto* per = box->get("periodic") ? box->get("periodic")->as_array() : nullptr;
    if (per) {
      if (per->size() != 3) throw InputError("[box] periodic must be three booleans");
      for (std::size_t a = 0; a < 3; ++a) {
        // is_boolean: value<bool>() would also take an integer (1, 7) as true.
        if (!(*per)[a].is_boolean()) throw InputError("[box] periodic must be three booleans");
        e.box.periodic[a] = *(*per)[a].value<bool>();
      }
    } else
      e.box.periodic = {false, false, false};
  } else {
    // No box: a closed one around the particles, wide enough for them to fly apart a little.
    const double margin = 20 * r_max;
    for (int a = 0; a < 3; ++a)
      e.box.lower[a] = T(lo[a] - margin), e.box.upper[a] = T(hi[a] + margin);
    e.box.periodic = {false, false, false};
  }

  fs::create_directories(dir);
  const fs::path traj_file = dir / "trajectory.csv", contacts_file = dir / "contacts.csv";
  if (run_text.restart) {
    // The engine as it was, and the outputs cut back to what had been written at that moment.
    io::load_engine(*run_text.restart, e);
    e.setup(true);
    const auto& h = run_text.restart->header();
    fs::resize_file(traj_file, h["trajectory_bytes"].get<std::uintmax_t>());
    fs::resize_file(contacts_file, h["contacts_bytes"].get<std::uintmax_t>());
  } else {
    e.setup();
  }
  Output out;
  out.traj = std::fopen(traj_file.c_str(), run_text.restart ? "a" : "w");
  out.contacts = std::fopen(contacts_file.c_str(), run_text.restart ? "a" : "w");
  if (!out.traj || !out.contacts) throw InputError("cannot write into --out " + dir.string());
  if (!run_text.restart) {
    std::fputs("t,id,x,y,z,vx,vy,vz,wx,wy,wz\n", out.traj);
    std::fputs("t,i,j,overlap,fn,ft,channel\n", out.contacts);
    write_state(e, out);
  }
  auto checkpoint = [&] {
    std::fflush(out.traj), std::fflush(out.contacts);
    io::CheckpointWriter w;
    io::save_engine(w, e);
    w.save(dir / "checkpoint.bin", {{"scene", run_text.scene},
                                    {"trajectory_bytes", fs::file_size(traj_file)},
                                    {"contacts_bytes", fs::file_size(contacts_file)}});
  };
  const auto steps = std::int64_t(std::llround(duration / double(e.dt)));
  const auto every = std::max<std::int64_t>(1, std::llround(interval / double(e.dt)));
  const auto checkpoint_every =
      checkpoint_interval > 0
          ? std::max<std::int64_t>(1, std::llround(checkpoint_interval / double(e.dt)))
          : steps + 1;
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
  for (std::int64_t s = e.step_count + 1; s <= steps; ++s) {
    e.step();
    if (s % every == 0 || s == steps) write_state(e, out);
    if (s % checkpoint_every == 0) checkpoint();
    if (stop_signal) {
      checkpoint();
      fmt::print(stderr,
                 "collide: signal {} at step {}: checkpoint written; continue with collide "
                 "--restart {}\n",
                 int(stop_signal), s, dir.string());
      return 128 + int(stop_signal);
    }
  }
  fmt::print("collide: {} particles, {} steps of {:.4g} s, output in {}\n", e.particles.size(),
             steps, double(e.dt), dir.string());
  return 0;
}

template <class T>
int dispatch_model(const toml::table& root, const fs::path& dir, const RunText& run_text) {
  using namespace dem::input;
  const auto mats = materials(root);
  HertzMindlin<T> contact(mats, pair_overrides(root, mats));
  const auto* model = root["model"].as_table();
  const std::string kind = model ? text(*model, "[model]", "kind", "dry") : "dry";
  if (model) check_keys(*model, "[model]", {"kind"});
  if (kind == "dry") {
    if (root.get("lubrication")) throw InputError("[lubrication] given but [model] kind = \"dry\"");
    return simulate<T>(root, Dry<T>(contact), dir, run_text);
  }
  if (kind == "lubricated") {
    const auto* lub = root["lubrication"].as_table();
    if (!lub) throw InputError("[model] kind = \"lubricated\" needs a [lubrication] table");
    return simulate<T>(root, Lubricated<T>(contact, lubrication<T>(*lub, "[lubrication]")), dir,
                       run_text);
  }
  reject("[model] kind", "\"" + kind + "\"", "\"dry\" or \"lubricated\"");
}

int run_scene(const std::string& scene, const fs::path& dir, const RunText& run_text) {
  using namespace dem::input;
  toml::table root;
  try {
    root = toml::parse(run_text.scene, scene);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}:{}:{}: {}", scene, e.source().begin.line,
                                 e.source().begin.column, e.description()));
  }
  check_keys(root, "the scene",
             {"run", "model", "material", "pair", "particle", "plane", "box", "lubrication"});
  const auto* run = root["run"].as_table();
  if (!run) throw InputError("the scene needs a [run] table with dt, duration, output_interval");
  check_keys(*run, "[run]",
             {"dt", "duration", "output_interval", "checkpoint_interval", "precision", "skin",
              "prune_margin_of_skin", "gravity"});
  const std::string precision = text(*run, "[run]", "precision", "double");
  if (precision == "double") return dispatch_model<double>(root, dir, run_text);
  if (precision == "float") return dispatch_model<float>(root, dir, run_text);
  reject("[run] precision", "\"" + precision + "\"", "\"double\" or \"float\"");
}

} // namespace

int main(int argc, char** argv) {
  CLI::App app{"collide: run a small DEM scene from a TOML file"};
  std::string scene, out, restart_dir;
  app.add_option("scene", scene, "scene file (TOML)")->check(CLI::ExistingFile);
  app.add_option("--out", out, "output directory");
  app.add_option("--restart", restart_dir, "continue the run in DIR from its checkpoint");
  CLI11_PARSE(app, argc, argv);
  try {
    RunText run_text;
    std::optional<io::CheckpointReader> checkpoint;
    if (!restart_dir.empty()) {
      if (!scene.empty() || !out.empty())
        throw InputError("--restart DIR takes no scene and no --out (both come from DIR)");
      checkpoint.emplace(fs::path(restart_dir) / "checkpoint.bin");
      run_text.scene = checkpoint->header()["scene"].get<std::string>();
      run_text.restart = &*checkpoint;
      scene = restart_dir + "/checkpoint.bin";
      out = restart_dir;
    } else {
      if (scene.empty() || out.empty()) throw InputError("give a scene file and --out DIR");
      std::stringstream text;
      text << std::ifstream(scene).rdbuf();
      run_text.scene = text.str();
    }
    return run_scene(scene, out, run_text);
  } catch (const InputError& e) {
    fmt::print(stderr, "collide: error: {}\n", e.what());
    return 2;
  }
}
