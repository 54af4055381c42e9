// Stress tests at the edges of the paper's range (issue: numerical stability). Each runs a small
// cell briefly and states what it expects: the run ends normally (no watchdog stop: no overlap
// above 0.1 R, no runaway kinetic energy, no particle through a wall), with finite results in a
// physical band.
#include "binaries.hpp"
#include "relative.hpp"

#include <cmath>
#include <cstdlib>
#include <doctest/doctest.h>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {
int run(const std::string& binary, const std::string& args, const std::string& name,
        std::string& log) {
  const fs::path dir = fs::temp_directory_path() / ("dem_stress_" + name);
  fs::remove_all(dir);
  const auto r =
      dem_test::run_driver(binary, args + " --out " + dir.string(), dir.string() + ".log");
  log = r.log;
  return r.code;
}
json summary(const std::string& name) {
  return json::parse(
      std::ifstream(fs::temp_directory_path() / ("dem_stress_" + name) / "summary.json"));
}
const std::string cell =
    " --set particles=500 --set length_x=0.008 --set length_y=0.008 --set plots=false "
    "--set shear_strain=0.3 --set transient_strain=0 --set wall_speed=0.3";
} // namespace

TEST_CASE("normal stress 1 Pa: the cell compresses to it and shears") {
  std::string log;
  // u_h = 0.01 m/s keeps I_c ~ 0.04 at this stress (sqrt(sigma/rho) = 0.019 m/s).
  REQUIRE_MESSAGE(run("shear_cell", cell + " --set normal_stress=1 --set wall_speed=0.01",
                      "sigma_low", log) == 0,
                  log);
  const auto s = summary("sigma_low");
  // The imposed stress is carried on average (15%: a short run of a 500-sphere cell).
  CHECK(s["sigma"]["mean"].get<double>() == dem_test::within(1.0, 0.15));
  CHECK(s["phi"]["mean"].get<double>() > 0.5);
  CHECK(s["phi"]["mean"].get<double>() < 0.65);
}

TEST_CASE("beyond the soft default material: sigma = 1e5 Pa and u_h = 10 m/s stop cleanly") {
  // With E = 1e7 Pa, sigma = 1e5 Pa gives sigma/E* ~ 0.02 and overlaps of ~0.1 R; impacts at
  // 2 u_h = 20 m/s give a Hertz delta_max ~ 0.8 R. Both are outside what the contact model means,
  // and the watchdog must stop the run with a clear message (never silent garbage). A user raises
  // youngs_modulus for such scenes.
  for (const std::string extra : {" --set normal_stress=1e5", " --set wall_speed=10"}) {
    std::string log;
    const int code = run("shear_cell", cell + extra, "soft_limit", log);
    INFO(extra << ": " << log);
    CHECK(code == 3);
    CHECK(log.find("overlap by") != std::string::npos);
    CHECK(log.find("try dt =") != std::string::npos);
  }
}

TEST_CASE("diameters spread from 0.5 to 2 mm: the cell runs and packs denser than 1-1.5 mm") {
  // Small spheres fill the gaps between large ones: the wide spread's phi lies above the default
  // spread's in the same cell, by more than 3 combined standard errors.
  std::string log;
  const std::string box = " --set length_x=0.01 --set length_y=0.01";
  REQUIRE_MESSAGE(run("shear_cell",
                      cell + box + " --set diameter_min=0.5e-3 --set diameter_max=2e-3",
                      "wide_sizes", log) == 0,
                  log);
  REQUIRE_MESSAGE(run("shear_cell", cell + box, "default_sizes", log) == 0, log);
  const auto wide = summary("wide_sizes")["phi"], narrow = summary("default_sizes")["phi"];
  const double w = wide["mean"].get<double>(), d = narrow["mean"].get<double>();
  INFO("phi: wide sizes " << w << ", default sizes " << d);
  CHECK(w - d > 3 * std::hypot(wide["stderr"].get<double>(), narrow["stderr"].get<double>()));
}

TEST_CASE("a scene created with a 20% overlap relaxes without creating energy") {
  // Two elastic (e = 1) glass beads of R = 0.5 mm overlapping by 0.2 R at rest: the Hertz energy
  // stored, U = (8/15) E* sqrt(R*) delta^(5/2), all turns kinetic as they fly apart. Velocity
  // Verlet's energy error is ~(omega dt)^2 / 4 of it, omega = sqrt(k_n / m*) ~ 5e4 1/s at the
  // start (k_n = 2 E* sqrt(R* delta)), so ~2e-6 at dt = 5e-8 s, and the velocities are written
  // to 9 digits: 1e-4 of U holds both with room, and an unstable step would miss it by far.
  const fs::path dir = fs::temp_directory_path() / "dem_stress_overlap";
  fs::create_directories(dir);
  std::ofstream(dir.string() + ".toml") << R"(
[run]
dt = 5e-8
duration = 2e-4
output_interval = 2e-4
)" + dem_test::glass_material_toml("elastic_glass", 1.0) +
                                               R"([[particle]]
material = "elastic_glass"
radius = 5e-4
position = [0.0, 0.0, 0.0]
[[particle]]
material = "elastic_glass"
radius = 5e-4
position = [0.9e-3, 0.0, 0.0]
)";
  std::string log;
  REQUIRE_MESSAGE(run("collide", dir.string() + ".toml", "overlap", log) == 0, log);
  std::ifstream traj(dir / "trajectory.csv");
  std::string line, last0, last1;
  std::getline(traj, line);
  while (std::getline(traj, line))
    last0 = last1, last1 = line;
  auto vx = [](const std::string& row) { return dem_test::csv_field(row, 5); }; // t,id,x,y,z,vx
  const double m = 2650 * 4.0 / 3 * M_PI * std::pow(5e-4, 3), es = 1e7 / (2 * 0.91), rs = 2.5e-4,
               d = 1e-4;
  const double stored = 8.0 / 15 * es * std::sqrt(rs) * std::pow(d, 2.5);
  const double kinetic = 0.5 * m * (vx(last0) * vx(last0) + vx(last1) * vx(last1));
  CHECK(kinetic == dem_test::within(stored, 1e-4));
}
