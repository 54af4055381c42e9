// The collide binary as a user runs it: a good scene gives the asked restitution in its CSV
// output; each bad scene stops with exit code 2 and a message naming the key, value and range.
#include "binaries.hpp"
#include "relative.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <doctest/doctest.h>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {
const std::string base = R"(
[run]
dt = 2e-7
duration = 2e-4
output_interval = 1e-5
[model]
kind = "dry"
)" + dem_test::glass_material +
                         R"([[particle]]
material = "glass"
radius = 6e-4
position = [0.0, 0.0, 0.0]
velocity = [0.25, 0.0, 0.0]
[[particle]]
material = "glass"
radius = 5e-4
position = [1.11e-3, 0.0, 0.0]
velocity = [-0.25, 0.0, 0.0]
)";

struct Result {
  int code;
  std::string output;
};

Result run_collide(const std::string& scene_text, const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("dem_collide_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir / "scene.toml") << scene_text;
  const auto r = dem_test::run_driver(
      "collide", (dir / "scene.toml").string() + " --out " + (dir / "out").string(), dir / "log");
  return {r.code, r.log};
}

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto at = s.find(from);
  REQUIRE(at != std::string::npos);
  return s.replace(at, from.size(), to);
}
// The two beads of `base` with lubrication (the [lubrication] table's body `lubrication`), with
// `run_keys` in place of base's dt, duration and output_interval and bead 2's centre at x = `x2`:
// the rows of the trajectory it writes, header left out.
std::vector<std::string> lubricated_run(const std::string& name, const std::string& lubrication,
                                        const std::string& run_keys, const std::string& x2) {
  std::string scene =
      replace(base, "kind = \"dry\"", "kind = \"lubricated\"\n[lubrication]\n" + lubrication);
  scene = replace(scene, "dt = 2e-7\nduration = 2e-4\noutput_interval = 1e-5", run_keys);
  scene = replace(scene, "position = [1.11e-3, 0.0, 0.0]", "position = [" + x2 + ", 0.0, 0.0]");
  const auto r = run_collide(scene, name);
  REQUIRE_MESSAGE(r.code == 0, r.output);
  std::ifstream traj(fs::temp_directory_path() / ("dem_collide_" + name) / "out" /
                     "trajectory.csv");
  std::vector<std::string> rows;
  std::string line;
  std::getline(traj, line);
  while (std::getline(traj, line))
    rows.push_back(line);
  REQUIRE(rows.size() >= 2);
  return rows;
}
// The rebound's relative speed over the approach speed (0.5 m/s in `base`) from the last two rows
// of run `name`'s trajectory (bead 1, then bead 2, at the last output time).
double rebound_e(const std::string& name) {
  std::ifstream traj(fs::temp_directory_path() / ("dem_collide_" + name) / "out" /
                     "trajectory.csv");
  std::string line, last0, last1;
  while (std::getline(traj, line))
    last0 = last1, last1 = line;
  const auto vx = [](const std::string& row) {
    return dem_test::csv_field(row, 5);
  }; // t,id,x,y,z,vx
  return (vx(last1) - vx(last0)) / 0.5;
}
} // namespace

TEST_CASE("collide writes trajectory and contacts; the rebound gives the asked restitution") {
  const auto r = run_collide(base, "good");
  REQUIRE(r.code == 0);
  const fs::path out = fs::temp_directory_path() / "dem_collide_good" / "out";
  std::ifstream traj(out / "trajectory.csv"), contacts(out / "contacts.csv");
  std::string header, line;
  std::getline(traj, header);
  CHECK(header == "t,id,x,y,z,vx,vy,vz,wx,wy,wz");
  std::getline(contacts, header);
  CHECK(header == "t,i,j,overlap,fn,ft,channel");
  std::getline(contacts, line);
  CHECK(line.find(",0,1,") != std::string::npos);
  CHECK(line.find(",contact") != std::string::npos);
  // Relative rebound speed / approach speed = e = 0.8, within the 2e-3 test_hertz holds at
  // t_c/200 (here dt = 2e-7 s, ~t_c/650).
  CHECK(std::abs(rebound_e("good") - 0.8) <= 2e-3);
}

TEST_CASE("collide with attractive_damping: the unclipped dashpot still gives the asked e") {
  // alpha(e) is solved for the unclipped model (test_hertz: the same 2e-3 at t_c/200), so the
  // rebound keeps e = 0.8 although the contact now pulls before it ends.
  const auto r = run_collide(
      replace(base, "friction = 0.5", "friction = 0.5\nattractive_damping = true"), "attractive");
  REQUIRE_MESSAGE(r.code == 0, r.output);
  CHECK(std::abs(rebound_e("attractive") - 0.8) <= 2e-3);
}

TEST_CASE("bad scenes stop before running, naming key, value and allowed range") {
  struct Case {
    std::string name, from, to, expect;
  };
  const Case cases[] = {
      {"restitution", "restitution = 0.8", "restitution = 1.2",
       "restitution = 1.2 is not allowed; allowed: 0 < e <= 1"},
      {"friction", "friction = 0.5", "friction = -0.1",
       "friction = -0.1 is not allowed; allowed: finite >= 0"},
      {"modulus", "youngs_modulus = 1e7", "youngs_modulus = 0",
       "youngs_modulus = 0 is not allowed"},
      {"poisson", "poisson_ratio = 0.3", "poisson_ratio = 0.5",
       "poisson_ratio = 0.5 is not allowed; allowed: -1 < nu < 0.5"},
      {"misspelled", "output_interval", "output_intervall",
       "unknown key 'output_intervall' in [run]"},
      {"kind", "kind = \"dry\"", "kind = \"wet\"", "[model] kind = \"wet\" is not allowed"},
      {"radius", "radius = 5e-4", "radius = -5e-4",
       "radius = -0.0005 is not allowed; allowed: > 0 m"},
      {"viscosity", "kind = \"dry\"", "kind = \"lubricated\"\n[lubrication]\nviscosity = -1.0",
       "viscosity = -1 is not allowed; allowed: finite >= 0 Pa s"},
      {"gaps", "kind = \"dry\"",
       "kind = \"lubricated\"\n[lubrication]\nviscosity = 0.1\ngap_min = 2e-4\ngap_max = 1e-4",
       "gap_min = 0.0002 m must be below gap_max = 0.0001 m"},
      {"integrator", "kind = \"dry\"",
       "kind = \"lubricated\"\n[lubrication]\nviscosity = 0.1\nintegrator = \"euler\"",
       "[lubrication] integrator = \"euler\" is not allowed; allowed: \"explicit\" or "
       "\"implicit\""},
      {"far_every", "kind = \"dry\"",
       "kind = \"lubricated\"\n[lubrication]\nviscosity = 0.1\nfar_every = 2.5",
       "[lubrication] far_every = 2.5 is not allowed; allowed: an integer, 1 (no far field) to "
       "1e6"},
      {"far_gap", "kind = \"dry\"",
       "kind = \"lubricated\"\n[lubrication]\nviscosity = 0.1\nfar_every = 4\nfar_gap = 2e-3",
       "[lubrication] far_gap = 0.002 m; allowed: 0 <= far_gap < gap_max = 0.00125 m"},
      // The engine's refusal in the case's words (input::refuse_far_field).
      {"far_implicit", "kind = \"dry\"",
       "kind = \"lubricated\"\n[lubrication]\nviscosity = 0.1\nintegrator = \"implicit\"\n"
       "far_every = 4",
       "[lubrication] far_every = 4 with [lubrication] integrator = implicit"},
      // A run shorter than half a step would round to no step at all.
      {"short", "duration = 2e-4", "duration = 1e-9",
       "[run] duration = 1e-09 is not allowed; allowed: >= dt / 2"},
      // A boolean is a boolean: value<bool> would have taken an integer as true.
      {"tangential_int", "kind = \"dry\"",
       "kind = \"lubricated\"\n[lubrication]\nviscosity = 0.1\ntangential = 1",
       "tangential must be true or false"},
      {"attractive_int", "friction = 0.5", "friction = 0.5\nattractive_damping = 1",
       "[[material]] #1.attractive_damping must be true or false"},
  };
  for (const auto& c : cases) {
    const auto r = run_collide(replace(base, c.from, c.to), c.name);
    INFO(c.name << ": " << r.output);
    CHECK(r.code == 2);
    CHECK(r.output.find(c.expect) != std::string::npos);
    CHECK(!fs::exists(fs::temp_directory_path() / ("dem_collide_" + c.name) / "out" /
                      "trajectory.csv"));
  }
}

TEST_CASE("collide --restart continues from a mid-contact checkpoint to bit-identical outputs") {
  // An oblique frictional impact (tangential history in use) checkpointed at t = 4e-5 s, while
  // the spheres touch; restarting a copy of the run directory from that checkpoint must
  // reproduce both CSV files byte for byte (the outputs are cut back to the checkpoint and the
  // engine, pair list and history are restored exactly).
  std::string scene =
      replace(base, "duration = 2e-4", "duration = 1e-4\ncheckpoint_interval = 4e-5");
  scene = replace(scene, "position = [1.11e-3, 0.0, 0.0]", "position = [1.07e-3, 3e-4, 0.0]");
  const auto r = run_collide(scene, "restart");
  REQUIRE_MESSAGE(r.code == 0, r.output);
  const fs::path full = fs::temp_directory_path() / "dem_collide_restart" / "out";
  const std::string contacts = dem_test::read_text(full / "contacts.csv");
  REQUIRE(contacts.find("\n4e-05,0,1,") != std::string::npos); // in contact at the checkpoint
  const fs::path copy = fs::temp_directory_path() / "dem_collide_restart_copy";
  fs::remove_all(copy);
  fs::copy(full, copy);
  const auto again =
      dem_test::run_driver("collide", "--restart " + copy.string(), copy.string() + ".log");
  REQUIRE_MESSAGE(again.code == 0, again.log);
  CHECK(dem_test::read_text(copy / "trajectory.csv") ==
        dem_test::read_text(full / "trajectory.csv"));
  CHECK(dem_test::read_text(copy / "contacts.csv") == contacts);
  // A truncated checkpoint is refused with a clear error.
  fs::resize_file(copy / "checkpoint.bin", fs::file_size(copy / "checkpoint.bin") - 10);
  const auto bad =
      dem_test::run_driver("collide", "--restart " + copy.string(), copy.string() + ".log2");
  CHECK(bad.code == 2);
  CHECK(bad.log.find("truncated or corrupt") != std::string::npos);
}

// Scene: the two beads of `base` with Pitois lubrication (eta = 0.01 Pa s, gap_max = 1.25 mm),
// starting 1.5 mm apart (out of range) and run until they are out of range again, with each
// lubrication integrator at dt = 5e-7 s (t_c / 270). Claims: the fluid takes energy (the rebound
// is slower than the dry e = 0.8 by more than the 0.5% the dry rebound is checked to), and
// explicit Verlet and backward Euler agree to 1e-3: they differ by O(c dt / m*) per step in the
// damping (c_n at gap_min / m* ~ 130 /s, times dt: ~7e-5, over a total decay of order 1) and
// share the contact phase.
TEST_CASE("a wet head-on rebound is the same with either lubrication integrator") {
  double rebound[2];
  const char* integrators[2] = {"explicit", "implicit"};
  for (int k = 0; k < 2; ++k) {
    const auto rows = lubricated_run(
        std::string("wet_") + integrators[k],
        std::string("viscosity = 0.01\ngap_max = 1.25e-3\nintegrator = \"") + integrators[k] + "\"",
        "dt = 5e-7\nduration = 1.2e-2\noutput_interval = 1e-3", "2.61e-3");
    const auto& last0 = rows[rows.size() - 2];
    const auto& last1 = rows.back();
    const auto field = [](const std::string& row, int i) { return dem_test::csv_field(row, i); };
    // Out of range at the end: centre distance above r_a + r_b + gap_max = 2.35 mm.
    REQUIRE(field(last1, 2) - field(last0, 2) > 2.35e-3);
    rebound[k] = (field(last1, 5) - field(last0, 5)) / 0.5;
  }
  CHECK(rebound[0] > 0);
  CHECK(rebound[0] < 0.8 * (1 - 5e-3));
  CHECK(std::abs(rebound[1] - rebound[0]) <= 1e-3 * rebound[0]);
}

// The same wet rebound (explicit) with the far field held for K = 8 steps, beyond 0.3 mm and
// beyond contact (no far_gap: the default 0). Claim: the rebound moves by less than the hold's
// bound (tests/test_far_field.cpp): the relative velocity by at most 2 (K - 1) dt TV(F)/m*, where
// the far force rises and falls on the way in and again on the way out, TV(F) <= 4 F_max,
// F_max = 6 pi eta R*^2 v/delta at v <= 0.5 m/s and the smallest delta it is held at, the far gap
// or gap_min (1.25e-4 m, the default) below it (the normal term; the beads meet head-on, so there
// is no tangential one). R* = 0.273 mm, m* = 0.88 mg: beyond 0.3 mm
// |d e| <= 2 * 7 * 5e-7 s * 4 * 2.3e-5 N / (0.88e-6 kg * 0.5 m/s) = 1.5e-3, beyond contact 3.6e-3.
TEST_CASE("a wet rebound with the far field held for 8 steps moves by less than the hold's bound") {
  const auto rebound_with = [](const std::string& name, const std::string& far) {
    const auto rows =
        lubricated_run(name, far + "viscosity = 0.01\ngap_max = 1.25e-3",
                       "dt = 5e-7\nduration = 1.2e-2\noutput_interval = 1e-3", "2.61e-3");
    const auto field = [](const std::string& row, int i) { return dem_test::csv_field(row, i); };
    return (field(rows.back(), 5) - field(rows[rows.size() - 2], 5)) / 0.5;
  };
  const double every_step = rebound_with("wet_far_0", "");
  const double r_star = 6e-4 * 5e-4 / 11e-4, m1 = 2650 * 4.0 / 3 * M_PI * 6e-4 * 6e-4 * 6e-4,
               m2 = 2650 * 4.0 / 3 * M_PI * 5e-4 * 5e-4 * 5e-4, m_star = m1 * m2 / (m1 + m2);
  struct Far {
    double gap;
    const char *name, *lines;
  };
  for (const Far far : {Far{3e-4, "wet_far_1", "far_every = 8\nfar_gap = 3e-4\n"},
                        Far{0.0, "wet_far_contact", "far_every = 8\n"}}) { // 0: the default
    const double far_gap = far.gap, held = rebound_with(far.name, far.lines);
    const double f_max = 6 * M_PI * 0.01 * r_star * r_star * 0.5 / std::max(far_gap, 1.25e-4);
    const double bound = 2 * 7 * 5e-7 * 4 * f_max / m_star / 0.5;
    INFO("far gap " << far_gap << ": every step " << every_step << ", held " << held << ", bound "
                    << bound);
    CHECK(std::abs(held - every_step) <= bound);
    CHECK(held != every_step); // the hold acted
  }
}

// Scene: the two beads of `base` 2e-5 m apart at eta = 50 Pa s, 200 steps of dt = 1e-5 s:
// c_n dt / m* = 6 pi eta R*^2 / gap_min * dt / m* ~ 6.4, above explicit Verlet's bound of 2 for
// damping. Claims: the explicit run blows up (a bead ends faster than the 0.25 m/s it started
// with); backward Euler is stable at any dt and, this overdamped, leaves the beads moving together
// at the centre-of-mass speed 0.25 (m1 - m2)/(m1 + m2) (m ~ r^3), to 1e-8 relative: the pair
// forces conserve momentum, the solve for two beads on a line converges to rounding (two
// conjugate-gradient iterations, far inside its 1e-6 tolerance), and the CSV's 9 significant
// digits round by at most 5e-9.
TEST_CASE(
    "backward Euler keeps a stiff lubricated collision stable where explicit Verlet blows up") {
  double fastest[2], v_end[2][2];
  const char* integrators[2] = {"explicit", "implicit"};
  for (int k = 0; k < 2; ++k) {
    const auto rows =
        lubricated_run(std::string("stiff_") + integrators[k],
                       std::string("viscosity = 50.0\nintegrator = \"") + integrators[k] + "\"",
                       "dt = 1e-5\nduration = 2e-3\noutput_interval = 1e-4", "1.12e-3");
    fastest[k] = 0;
    for (const auto& row : rows)
      fastest[k] = std::max(fastest[k], std::abs(dem_test::csv_field(row, 5)));
    v_end[k][0] = dem_test::csv_field(rows[rows.size() - 2], 5);
    v_end[k][1] = dem_test::csv_field(rows.back(), 5);
  }
  CHECK(fastest[0] > 0.25);
  CHECK(fastest[1] <= 0.25);
  const double v_cm = 0.25 * (0.216 - 0.125) / (0.216 + 0.125); // radii 0.6 and 0.5 mm, cubed
  CHECK(std::abs(v_end[1][0] - v_cm) <= 1e-8 * v_cm);
  CHECK(std::abs(v_end[1][1] - v_cm) <= 1e-8 * v_cm);
}
