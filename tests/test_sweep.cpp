// The sweep runner on cases/sweeps/tiny.toml (4 small cases): its table, its resume after a
// SIGTERM mid-sweep, the MPI runner on 2 ranks, and its refusal of bad sweep files. Each case is
// deterministic and a shear_cell restart is bit-identical, so every route must give the same
// table, except the wall time, which is the one column that may differ.
#include "binaries.hpp"

#include <doctest/doctest.h>
#include <filesystem>
#include <fmt/format.h>
#include <fstream>
#include <vector>

namespace fs = std::filesystem;

namespace {
const std::string tiny = std::string(std::getenv("DEM_SOURCE")) + "/cases/sweeps/tiny.toml";

// results.csv without the wall_time_s column (the last one).
std::string table_without_wall_time(const fs::path& out) {
  std::ifstream in(out / "results.csv");
  std::string line, text;
  while (std::getline(in, line))
    text += line.substr(0, line.rfind(',')) + "\n";
  return text;
}

int count(const std::string& text, const std::string& what) {
  int n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1))
    ++n;
  return n;
}

fs::path fresh_dir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("dem_sweep_" + name);
  fs::remove_all(dir);
  return dir;
}
} // namespace

TEST_CASE("a sweep runs every case of its sets and tabulates them; interrupted, it resumes") {
  const fs::path whole = fresh_dir("whole");
  const auto r = dem_test::run_driver("sweep", tiny + " --out " + whole.string() + " --jobs 2",
                                      whole.string() + ".log");
  INFO(r.log);
  REQUIRE(r.code == 0);
  const std::string table = table_without_wall_time(whole);
  // 2 dry speeds + 2 viscosities of the range {1e-3, 1e-1, log}: 4 rows, all done.
  CHECK(count(table, ",done,") == 4);
  CHECK(table.find("wet_001,wet,done,lubricated,double,0.1,") != std::string::npos);
  CHECK(table.find("wet_000,wet,done,lubricated,double,0.001,") != std::string::npos);

  // SIGTERM once the third case has started: the running cases checkpoint, the sweep writes a
  // table with pending rows and exits 143; the same command again finishes it.
  const fs::path part = fresh_dir("part");
  const std::string args = tiny + " --out " + part.string() + " --jobs 2";
  const auto first =
      dem_test::interrupt_driver("sweep", args, part.string() + ".log", "starting wet_000");
  INFO(first.log);
  REQUIRE(first.code == 128 + SIGTERM);
  CHECK(first.log.find("interrupted; run the same command again") != std::string::npos);
  CHECK(count(table_without_wall_time(part), ",pending,") >= 1);
  // A pending row's parameters read as a done row's: strings bare (model = lubricated, not
  // 'lubricated'), so one filter finds every row of a model.
  CHECK(table_without_wall_time(part).find('\'') == std::string::npos);
  const auto second = dem_test::run_driver("sweep", args, part.string() + ".log2");
  INFO(second.log);
  REQUIRE(second.code == 0);
  CHECK(table_without_wall_time(part) == table);
  // Nothing finished is run again: the resumed sweep starts only what was left.
  CHECK(count(second.log, "starting ") + count(second.log, "resuming ") <= 3);

  // A third run has nothing to do and leaves the table as it was.
  const auto third = dem_test::run_driver("sweep", args, part.string() + ".log3");
  CHECK(third.code == 0);
  CHECK(third.log.find("0 to run") != std::string::npos);
  CHECK(table_without_wall_time(part) == table);

#ifdef DEM_HAVE_MPI
  // The MPI runner, 2 ranks with one case each at a time, gives the same table.
  const fs::path mpi = fresh_dir("mpi");
  const std::string mpirun = "mpirun --oversubscribe -n 2 ";
  const int status =
      std::system((mpirun + std::getenv("DEM_BUILD") + "/drivers/sweep_mpi " + tiny + " --out " +
                   mpi.string() + " --jobs 1 > " + mpi.string() + ".log 2>&1")
                      .c_str());
  INFO(dem_test::read_text(mpi.string() + ".log"));
  REQUIRE(WEXITSTATUS(status) == 0);
  CHECK(table_without_wall_time(mpi) == table);
#endif
}

TEST_CASE("the shipped sweep files are valid in every case (shear_cell --check on each)") {
  for (const std::string name : {"tiny", "quick", "paper", "variants"}) {
    const fs::path out = fresh_dir("dry_run_" + name);
    const auto r = dem_test::run_driver("sweep",
                                        std::string(std::getenv("DEM_SOURCE")) + "/cases/sweeps/" +
                                            name + ".toml --dry-run --out " + out.string(),
                                        out.string() + ".log");
    INFO(r.log);
    CHECK(r.code == 0);
    CHECK(r.log.find("all valid") != std::string::npos);
    CHECK(!fs::exists(out)); // a dry run writes nothing
  }
}

TEST_CASE("bad sweep files are refused before any case runs, naming the key and value") {
  const fs::path dir = fresh_dir("bad");
  fs::create_directories(dir);
  struct Bad {
    std::string text, message;
  };
  const std::vector<Bad> bad{
      {"[[set]]\nname = \"a\"\nwall_sped = [0.1]\n", "unknown key 'wall_sped'"},
      {"[[set]]\nname = \"a\"\nwall_speed = [-0.1]\n", "wall_speed = -0.1 is not allowed"},
      {"[[set]]\nname = \"a\"\nwall_speed = []\n", "has no values"},
      {"[[set]]\nname = \"a\"\nwall_speed = {from = 0, to = 1, count = 3, log = true}\n",
       "with log = true; allowed: both > 0"},
      {"[[set]]\nname = \"a\"\nwall_speed = {from = 0.1, to = 1, count = 0}\n",
       "count = 0 is not allowed"},
      {"[[set]]\nname = \"a\"\n[[set]]\nname = \"a\"\n", "name = 'a' is used twice"},
      {"[bases]\n", "unknown key 'bases'"},
      // The whole scene is checked, not only each key's range: 40 spheres cannot fill this cell.
      {"[[set]]\nname = \"a\"\nparticles = 40\nlength_x = 0.008\nlength_y = 0.008\n",
       "particles = 40 is too few"},
  };
  for (std::size_t k = 0; k < bad.size(); ++k) {
    const fs::path file = dir / fmt::format("bad{}.toml", k);
    std::ofstream(file) << bad[k].text;
    const auto r = dem_test::run_driver(
        "sweep", file.string() + " --out " + (dir / fmt::format("out{}", k)).string(),
        dir / fmt::format("log{}", k));
    INFO(bad[k].text << " -> " << r.log);
    CHECK(r.code == 2);
    CHECK(r.log.find(bad[k].message) != std::string::npos);
    // The message names the sweep file, not the probe file the check read.
    CHECK(r.log.find("sweep_check_") == std::string::npos);
    CHECK(!fs::exists(dir / fmt::format("out{}", k) / "results.csv"));
  }
}

// Scene: the tiny sweep's dry cell at two explicit dt (below its stable step), and at a third in a
// set whose overlap limit trips the watchdog. Claim: the table has one dt column, at the end,
// holding each case's dt, a failed case's as its set gives it (a set's dt was once a second
// column of the same name, which CSV readers drop or rename).
TEST_CASE("a set that varies dt gives one dt column: the dt each case ran with") {
  const fs::path dir = fresh_dir("dt");
  fs::create_directories(dir);
  const fs::path file = dir / "dt.toml";
  std::ofstream(file) << "[base]\nparticles = 200\nlength_x = 0.006\nlength_y = 0.006\n"
                         "shear_strain = 0.1\ntransient_strain = 0.05\nplots = false\n"
                         "wall_speed = 0.3\n[[set]]\nname = \"dt\"\ndt = [1e-6, 2e-6]\n"
                         "[[set]]\nname = \"tripped\"\ndt = 3e-6\nmax_overlap = 1e-6\n";
  const auto r = dem_test::run_driver(
      "sweep", file.string() + " --out " + (dir / "out").string() + " --jobs 2", dir / "log");
  INFO(r.log);
  REQUIRE(r.code == 3); // a case failed
  std::ifstream in(dir / "out" / "results.csv");
  std::string header, row;
  std::getline(in, header);
  CHECK(count("," + header + ",", ",dt,") == 1);
  // dt is the third column from the end (then steps, wall_time_s).
  std::vector<double> dts;
  while (std::getline(in, row)) {
    for (int k = 0; k < 2; ++k)
      row = row.substr(0, row.rfind(','));
    dts.push_back(std::stod(row.substr(row.rfind(',') + 1)));
  }
  CHECK(dts == std::vector<double>{1e-6, 2e-6, 3e-6});
  CHECK(count(dem_test::read_text(dir / "out" / "results.csv"), ",failed,") == 1);
}
