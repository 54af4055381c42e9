// The shear_cell binary on small cells (500 free spheres, 8 x 8 mm): short runs that check physics.
#include "binaries.hpp"
#include "relative.hpp"

#include <cmath>
#include <cstdlib>
#include <doctest/doctest.h>
#include <filesystem>
#include <fmt/format.h>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {
const std::string small =
    " --set particles=500 --set length_x=0.008 --set length_y=0.008 --set plots=false";

json run_cell(const std::string& name, const std::string& sets, int expect_code = 0,
              std::string* log = nullptr) {
  const fs::path dir = fs::temp_directory_path() / ("dem_shear_" + name);
  fs::remove_all(dir);
  const auto r =
      dem_test::run_driver("shear_cell", "--out " + dir.string() + sets, dir.string() + ".log");
  if (log) *log = r.log;
  INFO(r.log);
  REQUIRE(r.code == expect_code);
  if (expect_code != 0) return {};
  return json::parse(std::ifstream(dir / "summary.json"));
}

double mean(const json& s, const char* k) { return s[k]["mean"].get<double>(); }
double err(const json& s, const char* k) { return s[k]["stderr"].get<double>(); }

// Reads the named ASCII DataArray of a VTU file (and "Points" for positions).
std::vector<double> vtu_array(const fs::path& file, const std::string& name) {
  std::ifstream in(file);
  std::string text((std::istreambuf_iterator<char>(in)), {});
  const std::string tag = name == "Points" ? "<Points>" : "Name=\"" + name + "\"";
  auto at = text.find(tag);
  REQUIRE(at != std::string::npos);
  at = text.find('>',
                 text.find("<DataArray", name == "Points" ? at : text.rfind("<DataArray", at))) +
       1;
  std::stringstream s(text.substr(at, text.find("</DataArray>", at) - at));
  std::vector<double> v;
  for (double x; s >> x;)
    v.push_back(x);
  return v;
}
} // namespace

// Mean of correlated samples and its standard error, from the lag-1 autocorrelation rho:
// n_eff = n (1 - rho)/(1 + rho) (an AR(1) estimate of the independent samples).
struct MeanWithError {
  double mean, standard_error;
};
MeanWithError mean_with_error(const std::vector<double>& v) {
  const double n = double(v.size());
  double m = 0, var = 0, cov = 0;
  for (double x : v)
    m += x / n;
  for (std::size_t k = 0; k < v.size(); ++k) {
    var += (v[k] - m) * (v[k] - m) / n;
    if (k + 1 < v.size()) cov += (v[k] - m) * (v[k + 1] - m) / (n - 1);
  }
  const double rho = var > 0 ? std::clamp(cov / var, 0.0, 0.99) : 0;
  return {m, std::sqrt(var / (n * (1 - rho) / (1 + rho)))};
}

TEST_CASE("at rest (u_h = 0) the packing carries sigma on both walls") {
  const auto s = run_cell(
      "static", small + " --set wall_speed=0 --set shear_strain=1 --set transient_strain=0");
  // Static force balance: the time-averaged normal stresses on the top and bottom walls are
  // equal, and the bottom wall (pushed by sigma A = 200 Pa A, damped by c = sigma A / u_c) carries
  // sigma less its damping force: while the packing creeps (h falls by ~1% of u_c t), the
  // particles feel sigma (1 + (dh/dt) / u_c); the walls' inertia M dv / (A T) is ~1e-4 of that.
  // The packing keeps breathing after compression (the top-wall stress fluctuates by ~15-30 Pa
  // between samples, correlated over ~2 samples), so each mean is checked to 3 standard errors of
  // its samples, and those must be small enough (3 SE <= 20% of sigma) that a wrong stress, wall
  // area or wall force would fail.
  const auto& p = s["parameters"];
  CHECK(p["normal_stress"].get<double>() == 200);
  std::ifstream ts(fs::temp_directory_path() / "dem_shear_static" / "timeseries.csv");
  std::string line;
  std::getline(ts, line);
  std::vector<double> t, h, top, bottom;
  while (std::getline(ts, line)) {
    std::stringstream row(line);
    std::vector<double> v;
    for (std::string f; std::getline(row, f, ',');)
      v.push_back(std::stod(f));
    t.push_back(v[0]), h.push_back(v[2]), top.push_back(v[4]), bottom.push_back(v[5]);
  }
  REQUIRE(top.size() > 30);
  const double creep = (h.back() - h.front()) / (t.back() - t.front());
  const double expected = 200 * (1 + creep / p["compression_speed"].get<double>());
  for (const auto& wall : {top, bottom}) {
    const auto [m, se] = mean_with_error(wall);
    INFO("mean " << m << " Pa, standard error " << se << " Pa, expected " << expected << " Pa");
    CHECK(3 * se <= 0.2 * 200);
    CHECK(std::abs(m - expected) <= 3 * se);
  }
  CHECK(std::abs(mean(s, "mu_eff")) < 0.1); // no shear: only frozen-in tangential forces
}

TEST_CASE(
    "dry shear: momentum balance, literature mu_eff and phi at small I_c, mu_eff rising with I_c") {
  // I_c = gamma_dot <d> / sqrt(sigma/rho): u_h = 0.15 m/s over h ~ 15 mm gives I_c ~ 0.045,
  // u_h = 1 m/s (reached over 0.1 strain) gives I_c ~ 0.27. mu(I) of PHYSICS.md then predicts a
  // rise of ~0.09; the fast run is 24 strain units long so that its standard error (~0.013) makes
  // that rise several combined errors (a run is chaotic: any change of rounding reshuffles it).
  // The slow run's kinetic energy still grows for ~2.5 strain units (the velocity profile
  // developing; a 3-strain run was sometimes not yet stationary), so it runs 5.
  const auto slow = run_cell("dry_slow", small + " --set wall_speed=0.15 --set shear_strain=5");
  const auto fast = run_cell("dry_fast", small + " --set wall_speed=1.0 --set wall_speed_ramp=0.1 "
                                                 "--set shear_strain=24");
  INFO("I_c slow " << mean(slow, "I_c") << ", fast " << mean(fast, "I_c"));
  // Momentum balance of the free particles: in steady state the shear stress on the two walls is
  // the same, within the combined standard errors (3 sigma) of the two time averages. (While the
  // velocity profile still develops, the difference is the growth of the particles' momentum;
  // the driver's steady test includes the kinetic energy for that reason.)
  REQUIRE(slow["steady"].get<bool>());
  for (const auto* s : {&slow, &fast}) {
    if (!(*s)["steady"].get<bool>()) continue;
    const double d = std::abs(mean(*s, "tau_top") - mean(*s, "tau_bottom"));
    CHECK(d <= 3 * std::hypot(err(*s, "tau_top"), err(*s, "tau_bottom")) + 0.02 * mean(*s, "tau"));
  }
  // 3-D frictional spheres, mu_p = 0.5 (PHYSICS.md: mu_s 0.36-0.38, phi_c 0.59-0.60; mu rises
  // with I by ~0.26 I/(I + 0.28)): at I_c ~ 0.045, mu_eff 0.39-0.42 and phi ~0.58-0.60. The band
  // allows for a 500-sphere cell with wall slip: mu_eff 0.28-0.52, phi 0.55-0.62.
  CHECK(mean(slow, "I_c") < 0.06);
  CHECK(mean(slow, "mu_eff") > 0.28);
  CHECK(mean(slow, "mu_eff") < 0.52);
  CHECK(mean(slow, "phi") > 0.55);
  CHECK(mean(slow, "phi") < 0.62);
  CHECK(mean(fast, "I_c") > 3 * mean(slow, "I_c"));
  CHECK(mean(fast, "mu_eff") - mean(slow, "mu_eff") >
        2 * std::hypot(err(fast, "mu_eff"), err(slow, "mu_eff")));
  CHECK(mean(fast, "phi") < mean(slow, "phi")); // dilation with I_c
}

TEST_CASE("lubricated shear at fixed u_h: mu_eff grows with viscosity") {
  const std::string base =
      small + " --set model=lubricated --set wall_speed=0.3 --set shear_strain=2";
  const auto thin = run_cell("lub_thin", base + " --set viscosity=0.001");
  const auto thick = run_cell("lub_thick", base + " --set viscosity=0.3");
  INFO("I_v thin " << mean(thin, "I_v") << ", thick " << mean(thick, "I_v"));
  CHECK(mean(thick, "I_v") > 100 * mean(thin, "I_v"));
  CHECK(mean(thick, "mu_eff") - mean(thin, "mu_eff") >
        2 * std::hypot(err(thick, "mu_eff"), err(thin, "mu_eff")));
  CHECK(std::abs(mean(thick, "tau_v")) > std::abs(mean(thin, "tau_v")));
}

TEST_CASE("Z_c, phi_NR and T_g recomputed from the final snapshot agree with the driver") {
  const auto s = run_cell(
      "snapshot", small + " --set wall_speed=0.3 --set shear_strain=1 --set transient_strain=0.3");
  const fs::path vtu =
      fs::temp_directory_path() / "dem_shear_snapshot" / s["final"]["snapshot"].get<std::string>();
  const auto xyz = vtu_array(vtu, "Points"), r = vtu_array(vtu, "radius"),
             v = vtu_array(vtu, "velocity"), body = vtu_array(vtu, "body");
  const double lx = s["parameters"]["length_x"].get<double>(),
               ly = s["parameters"]["length_y"].get<double>();
  const std::size_t n = r.size();
  REQUIRE(xyz.size() == 3 * n);
  // Contacts: overlapping pairs (minimum image in x and y), brute force.
  std::vector<int> contacts(n, 0);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j) {
      if (body[i] >= 0 && body[i] == body[j]) continue;
      double dx = xyz[3 * i] - xyz[3 * j], dy = xyz[3 * i + 1] - xyz[3 * j + 1];
      const double dz = xyz[3 * i + 2] - xyz[3 * j + 2];
      dx -= lx * std::nearbyint(dx / lx), dy -= ly * std::nearbyint(dy / ly);
      if (std::sqrt(dx * dx + dy * dy + dz * dz) < r[i] + r[j]) ++contacts[i], ++contacts[j];
    }
  double zs[2] = {0, 0}, zn[2] = {0, 0}, free_n = 0, z_sum = 0;
  for (std::size_t k = 0; k < n; ++k)
    if (body[k] >= 0)
      zs[int(body[k])] += xyz[3 * k + 2], zn[int(body[k])] += 1;
    else
      free_n += 1, z_sum += contacts[k];
  const double zb = zs[0] / zn[0], zt = zs[1] / zn[1], h = zt - zb;
  const double d_mean = 1.25e-3, a = zb + 3 * d_mean, b = zt - 3 * d_mean;
  // Solid fraction of non-rattlers in the bulk slab: sphere-slab volumes by numerical quadrature
  // (independent of the driver's closed form).
  double nr = 0, all = 0;
  for (std::size_t k = 0; k < n; ++k) {
    if (body[k] >= 0) continue;
    const double c = xyz[3 * k + 2], rk = r[k];
    double vol = 0;
    const int m = 400;
    for (int q = 0; q < m; ++q) {
      const double z = c - rk + (q + 0.5) * 2 * rk / m;
      if (z >= a && z <= b) vol += M_PI * (rk * rk - (z - c) * (z - c)) * 2 * rk / m;
    }
    all += vol;
    if (contacts[k] > 1) nr += vol;
  }
  const auto& fin = s["final"];
  CHECK(fin["h"].get<double>() == dem_test::within(h, 1e-6));
  // Z_c: positions are written with 9 significant digits (1e-11 m at 2 cm) against overlaps of
  // ~1e-6 m, so the same contacts are found: equal to 1e-9 (a borderline pair would shift 1/500).
  CHECK(fin["Z_c"].get<double>() == dem_test::within(z_sum / free_n, 1e-9));
  // Quadrature with 400 slices: relative error ~1e-5 of each sphere's volume, ~2.5e-5 of a
  // sphere cut by the slab's faces (its boundary slice counted in or out whole), and the same
  // contacts as the driver's (Z_c above), so phi_NR carries only that error too: 2e-4 for both.
  const double area = lx * ly;
  CHECK(fin["phi"].get<double>() == dem_test::within(all / (area * (b - a)), 2e-4));
  CHECK(fin["phi_NR"].get<double>() == dem_test::within(nr / (area * (b - a)), 2e-4));
  // T_g: the slab's velocity fluctuations about a straight line u(z) fitted in each of 20 bins of
  // z/h, per component, n_b - 2 degrees of freedom per bin: here from the normal equations in raw
  // sums and explicit residuals (the driver centres its sums first).
  std::vector<std::size_t> slab;
  for (std::size_t k = 0; k < n; ++k)
    if (body[k] < 0 && xyz[3 * k + 2] >= a && xyz[3 * k + 2] <= b) slab.push_back(k);
  auto bin = [&](double z) { return std::size_t(std::clamp(int((z - zb) / h * 20), 0, 19)); };
  double fl = 0;
  for (std::size_t c = 0; c < 3; ++c) {
    std::vector<double> sn(20, 0), sz(20, 0), su(20, 0), szz(20, 0), szu(20, 0);
    for (const auto k : slab) {
      const double z = xyz[3 * k + 2], u = v[3 * k + c];
      const auto q = bin(z);
      sn[q] += 1, sz[q] += z, su[q] += u, szz[q] += z * z, szu[q] += z * u;
    }
    double ssr = 0, dof = 0;
    for (const auto k : slab) {
      const double z = xyz[3 * k + 2];
      const auto q = bin(z);
      if (sn[q] < 3) continue;
      const double slope = (sn[q] * szu[q] - sz[q] * su[q]) / (sn[q] * szz[q] - sz[q] * sz[q]);
      const double icept = (su[q] - slope * sz[q]) / sn[q];
      const double res = v[3 * k + c] - icept - slope * z;
      ssr += res * res, dof += 1 - 2 / sn[q]; // each bin: n_b samples, n_b - 2 dof
    }
    fl += ssr / dof / 3;
  }
  const double gamma = 0.3 / h;
  const double tg = fin["phi"].get<double>() * fl / (gamma * gamma * d_mean * d_mean);
  // Velocities are written with 8 significant digits (5e-9 of |u| ~ 0.3 m/s against
  // fluctuations of ~1e-2 m/s: ~3e-7 of T_g); allow 1e-5.
  CHECK(fin["T_g"].get<double>() == dem_test::within(tg, 1e-5));
}

TEST_CASE("a TOML case file sets the keys; --set overrides it; a misspelled key is refused") {
  const fs::path file = fs::temp_directory_path() / "dem_shear_case.toml";
  std::ofstream(file)
      << "model = \"dry\"\nparticles = 40\nnormal_stress = 150.0\nlength_x = 0.008\n"
         "length_y = 0.008\nplots = false\n";
  std::string log; // (fmt::format below: GCC 12 warns falsely on " " + std::string, -Wrestrict)
  // particles = 40 from the file is too few: the file was read (the message names its value).
  run_cell("case_file", fmt::format(" {}", file.string()), 2, &log);
  CHECK(log.find("particles = 40 is too few") != std::string::npos);
  const auto s =
      run_cell("case_file_set", fmt::format(" {} --set particles=500 --set wall_speed=0.3 --set "
                                            "shear_strain=0.3 --set transient_strain=0",
                                            file.string()));
  CHECK(s["parameters"]["normal_stress"].get<double>() == 150.0);
  CHECK(s["parameters"]["particles"].get<double>() == 500);
  std::ofstream(file) << "normal_stres = 150.0\n";
  run_cell("case_file_bad", fmt::format(" {}", file.string()), 2, &log);
  CHECK(log.find("unknown key 'normal_stres'") != std::string::npos);
}

// Scene: the 200-sphere cell of the tiny sweep, sheared 0.15 with plots on. Claims: the run leaves
// every output, the PNGs drawn from complete files (profile.csv and force_network.csv were once
// still unflushed when the plots read them, and two PNGs were missing); the velocity profile is
// averaged over the samples the means average, and each of those samples bins every free sphere
// once, so the mean counts per bin add up to the 200 spheres (to the 6 digits printed); the run's
// own shear steps are fewer than the engine's, which include the compression.
TEST_CASE("a run ends with its outputs complete, the profile averaged over the means' window") {
  const auto s = run_cell("outputs", " --set particles=200 --set length_x=0.006 --set "
                                     "length_y=0.006 --set wall_speed=0.3 --set shear_strain=0.15 "
                                     "--set transient_strain=0.05 --set plots=true");
  const fs::path dir = fs::temp_directory_path() / "dem_shear_outputs";
  for (const char* png : {"timeseries.png", "profile.png", "force_network.png"})
    CHECK_MESSAGE(fs::exists(dir / png), png);
  REQUIRE(s["samples_averaged"].get<int>() > 0);
  CHECK(s["profile_samples"] == s["samples_averaged"]);
  std::ifstream prof(dir / "profile.csv");
  std::string line;
  std::getline(prof, line);
  CHECK(line == "z_over_h,u_x_over_u_h,count");
  double spheres = 0;
  int bins = 0;
  while (std::getline(prof, line))
    spheres += std::stod(line.substr(line.rfind(',') + 1)), ++bins;
  CHECK(bins == 20);
  // 20 bins of ~10 spheres written to 6 digits: each within 5e-5, their sum within 1e-3 of 200.
  CHECK(spheres == dem_test::within(200, 5e-6));
  CHECK(s["shear_steps"].get<long>() > 0);
  CHECK(s["shear_steps"].get<long>() < s["steps"].get<long>());
}

// Scene: the small cell under a 10 kg loaded wall, which sinks far too slowly to load the packing
// within the compression's time limit. Claim: the run stops (exit 3) naming the limit and the
// wall's speed and stress against the criteria, instead of shearing a loose column.
TEST_CASE("a compression that does not settle in time stops the run") {
  std::string log;
  run_cell("unsettled",
           " --set particles=200 --set length_x=0.006 --set length_y=0.006 --set plots=false "
           "--set wall_mass=10",
           3, &log);
  CHECK(log.find("compression did not settle within") != std::string::npos);
  CHECK(log.find("within 10% of normal_stress = 200 Pa") != std::string::npos);
  CHECK(log.find("compressed to sigma") == std::string::npos);
}

TEST_CASE("bad input stops before anything runs") {
  std::string log;
  run_cell("bad_sigma", small + " --set normal_stress=-5", 2, &log);
  CHECK(log.find("normal_stress = -5 is not allowed") != std::string::npos);
  run_cell("bad_speed", small + " --set wall_speed=-1", 2, &log);
  CHECK(log.find("wall_speed = -1 is not allowed") != std::string::npos);
  run_cell("bad_key", small + " --set normal_stres=100", 2, &log);
  CHECK(log.find("unknown key 'normal_stres'") != std::string::npos);
  run_cell("narrow", " --set particles=500 --set length_x=0.0025 --set length_y=0.008", 2, &log);
  CHECK(log.find("pair-list range") != std::string::npos);
  run_cell("tiny", " --set particles=500 --set length_x=0.001 --set length_y=0.008", 2, &log);
  CHECK(log.find("below one lattice cell") != std::string::npos);
  run_cell("few", " --set particles=40 --set length_x=0.008 --set length_y=0.008", 2, &log);
  CHECK(log.find("particles = 40 is too few") != std::string::npos);
  // A run that ends within the transient has nothing to average (its means were all null).
  run_cell("short", small + " --set shear_strain=0.5 --set transient_strain=0.5", 2, &log);
  CHECK(log.find("shear_strain = 0.5 does not reach past transient_strain = 0.5") !=
        std::string::npos);
  // --restart continues in its own directory: another --out is refused, not ignored.
  const auto restart_out =
      dem_test::run_driver("shear_cell", "--restart /tmp --out /tmp/elsewhere",
                           (fs::temp_directory_path() / "dem_shear_restart_out.log").string());
  CHECK(restart_out.code == 2);
  CHECK(restart_out.log.find("no --out (the run continues in DIR)") != std::string::npos);
  // The far field: an integer, a lubricated model, the explicit integrator, and a hold K dt
  // within the explicit lubrication limit at the far gap (at eta = 0.5 Pa s the limit at gap_min
  // is ~10 us: 50 default steps are several times that).
  const std::string lubricated = small + " --set model=lubricated --set viscosity=0.05";
  run_cell("far_fraction", lubricated + " --set far_field_every=2.5", 2, &log);
  CHECK(log.find("far_field_every = 2.5; allowed: an integer >= 0 (0: auto)") != std::string::npos);
  run_cell("far_dry", small + " --set far_field_every=4", 2, &log);
  CHECK(log.find("far_field_every = 4: the model is dry") != std::string::npos);
  run_cell("far_implicit",
           lubricated + " --set far_field_every=4 --set lubrication_integrator=implicit", 2, &log);
  CHECK(log.find("far_field_every = 4 with lubrication_integrator = implicit") !=
        std::string::npos);
  run_cell("far_long",
           small + " --set model=lubricated --set viscosity=0.5 --set far_field_every=50", 2, &log);
  CHECK(log.find("far_field_every = 50: far_field_every dt = ") != std::string::npos);
  run_cell("far_unpruned", lubricated + " --set far_field_every=4 --set prune_margin_of_skin=0", 2,
           &log);
  CHECK(log.find("far_field_every = 4 needs the pruned pair list") != std::string::npos);
  run_cell("far_gap", lubricated + " --set far_field_every=4 --set far_field_gap=0.002", 2, &log);
  CHECK(log.find("far_field_gap = 0.002 m is not below gap_max = 0.00125 m") != std::string::npos);
  // Its one name stands for a value no number gives: a negative gap is refused, and so is any
  // other word, both naming the name.
  run_cell("far_gap_negative", lubricated + " --set far_field_gap=-1", 2, &log);
  CHECK(log.find("far_field_gap = -1 is not allowed; allowed: 0 <= far_field_gap <= inf m, or "
                 "\"gap_min\"") != std::string::npos);
  run_cell("far_gap_word", lubricated + " --set far_field_gap=contact", 2, &log);
  CHECK(log.find("far_field_gap = 'contact' is neither a number (m) nor \"gap_min\"") !=
        std::string::npos);
  // The default (auto) turns the far field off where it cannot run: an unpruned list is valid.
  const auto unpruned =
      dem_test::run_driver("shear_cell", "--check" + lubricated + " --set prune_margin_of_skin=0",
                           (fs::temp_directory_path() / "dem_shear_far_auto.log").string());
  CHECK_MESSAGE(unpruned.code == 0, unpruned.log);
}

namespace {
// A far shell as shear_cell prints it at start-up: its gap (m), hold K, K dt and limit (s).
struct PrintedShell {
  double gap;
  int every;
  double held, limit;
};
std::vector<PrintedShell> printed_shells(const std::string& sets) {
  const auto r =
      dem_test::run_driver("shear_cell", "--check" + sets,
                           (fs::temp_directory_path() / "dem_shear_far_shells.log").string());
  REQUIRE_MESSAGE(r.code == 0, r.log);
  const std::regex line(R"(far (?:field|shell \d+) beyond a gap of (\S+) m held for (\d+) steps )"
                        R"(\((\S+) s; the limit is (\S+) s\))");
  std::vector<PrintedShell> shells;
  for (auto it = std::sregex_iterator(r.log.begin(), r.log.end(), line);
       it != std::sregex_iterator(); ++it)
    shells.push_back(
        {std::stod((*it)[1]), std::stoi((*it)[2]), std::stod((*it)[3]), std::stod((*it)[4])});
  return shells;
}
} // namespace

// The far field's shells (far_field_shells, default 4), as auto holds them. The small cell's
// gap_min is <d>/10 = 0.125 mm and gap_max <d> = 1.25 mm, so four shells start at 0, 0.25, 0.5 and
// 1 mm (2^s gap_min). Claims: the first shell is held for the largest K_0 <= 8 with K_0 dt within
// half its limit (K_0 + 1 steps would pass it), shell s for K_0 times its limit over the first's
// (floor), so within half its own limit too; the holds grow
// outward (a shell held no longer than the one inside joins it), as do the limits. At
// eta = 0.05 Pa s contacts set dt and every shell holds; at 1 Pa s the stiffer lubrication leaves
// K_0 = 1, the inner shells join the near list, and the far field starts at the first shell held
// longer (0.5 mm), and where a case's dt passes half the first shell's limit, auto still holds the
// wider ones within half their own. far_field_shells = 1 is the single far field of the first gap;
// a fraction or more than 8 shells are refused, naming the key.
TEST_CASE("far_field_shells: each shell is held at the same fraction of its own limit") {
  const std::string lubricated = small + " --set model=lubricated";
  const double gap_min = 1.25e-4;
  // `first_shell`: the number s of the first printed shell; k0, limit0: the first shell's hold and
  // limit (printed by a one-shell run when the first shell joined the near list). The times are
  // printed to 6 digits, each within 5e-6 of itself: comparisons of two of them hold to 1e-5.
  constexpr double digits = 1e-5;
  const auto check_holds = [&](const std::vector<PrintedShell>& shells, int first_shell, int k0,
                               double limit0) {
    const double dt = shells[0].held / shells[0].every;
    CHECK(k0 * dt <= 0.5 * limit0 * (1 + digits));
    CHECK((k0 == 8 || (k0 + 1) * dt > 0.5 * limit0 * (1 - digits)));
    for (std::size_t s = 0; s < shells.size(); ++s) {
      const auto& sh = shells[s];
      const int index = first_shell + int(s); // its shell number s in 2^s gap_min
      INFO("shell " << index << " at " << sh.gap << " m");
      if (index == 0)
        CHECK(sh.gap == 0.0);
      else
        CHECK(sh.gap == dem_test::within(std::ldexp(gap_min, index), digits));
      CHECK(sh.held <= 0.5 * sh.limit * (1 + digits));
      const double k = k0 * sh.limit / limit0;
      CHECK(sh.every >= int(std::floor(k * (1 - digits))));
      CHECK(sh.every <= int(std::floor(k * (1 + digits))));
      if (s > 0) {
        CHECK(sh.every > shells[s - 1].every);
        CHECK(sh.limit > shells[s - 1].limit);
      }
    }
  };
  const auto thin = printed_shells(lubricated + " --set viscosity=0.05");
  REQUIRE(thin.size() == 4);
  check_holds(thin, 0, thin[0].every, thin[0].limit);
  const auto one = printed_shells(lubricated + " --set viscosity=0.05 --set far_field_shells=1");
  REQUIRE(one.size() == 1);
  CHECK(one[0].gap == 0.0);
  CHECK(one[0].every == thin[0].every);
  // At 1 Pa s K_0 = 1, so shear_cell prints no line for the first shell: its limit from a
  // one-shell run held for 2 steps (force_dt: 2 steps may pass the limit).
  const auto thick = printed_shells(lubricated + " --set viscosity=1");
  REQUIRE(thick.size() == 2); // beyond 0.5 and 1 mm
  const auto first =
      printed_shells(lubricated + " --set viscosity=1 --set far_field_shells=1 --set "
                                  "far_field_every=2 --set force_dt=true");
  REQUIRE(first.size() == 1);
  check_holds(thick, 4 - int(thick.size()), 1, first[0].limit);
  // A case's dt past half the first shell's limit (3.5 us against its 5.3 us): K_0 = 1, and the
  // wider shells are still held within half their own limits (K_0 times their limit over the
  // first's would be 2 and 6 steps, 0.59 and 0.66 of them).
  const auto coarse = printed_shells(lubricated + " --set viscosity=1 --set dt=3.5e-6");
  REQUIRE(!coarse.empty());
  for (const auto& sh : coarse)
    CHECK(sh.held <= 0.5 * sh.limit * (1 + digits));
  std::string log;
  run_cell("far_shells_fraction", lubricated + " --set far_field_shells=2.5", 2, &log);
  CHECK(log.find("far_field_shells = 2.5; allowed: an integer, 1 to 8") != std::string::npos);
  run_cell("far_shells_many", lubricated + " --set far_field_shells=9", 2, &log);
  CHECK(log.find("far_field_shells = 9 is not allowed; allowed: 1 <= far_field_shells <= 8") !=
        std::string::npos);
}

namespace {
// Runs `sets` whole, then interrupted (SIGTERM) after each log marker and restarted: the restarted
// run's summary, time series and final snapshot must equal the unbroken run's byte for byte.
json check_restart(const std::string& name, const std::string& sets,
                   const std::vector<std::string>& markers) {
  const auto full = run_cell(name + "_full", sets);
  const fs::path full_dir = fs::temp_directory_path() / ("dem_shear_" + name + "_full");
  using dem_test::read_text;
  // Restarts DIR (a copy of the run, stopped or finished) and checks every output against the
  // unbroken run's: the summary but its wall time, the time series, the profile (it averages the
  // samples' profiles, which the checkpoint carries), the force network and the last snapshot.
  const auto restart_matches = [&](const fs::path& dir, const std::string& log) {
    const auto r = dem_test::run_driver("shear_cell", "--restart " + dir.string(), log);
    REQUIRE_MESSAGE(r.code == 0, r.log);
    auto part = json::parse(std::ifstream(dir / "summary.json"));
    auto whole = full;
    part.erase("wall_time_s"), whole.erase("wall_time_s");
    CHECK(part == whole);
    const std::string last = full["final"]["snapshot"];
    for (const std::string& file : {std::string("timeseries.csv"), std::string("profile.csv"),
                                    std::string("force_network.csv"), last})
      CHECK_MESSAGE(read_text(dir / file) == read_text(full_dir / file), file);
  };
  for (const std::string& marker : markers) {
    INFO("interrupted after: " << marker);
    const fs::path dir = fs::temp_directory_path() / ("dem_shear_" + name + "_part");
    fs::remove_all(dir);
    const auto first = dem_test::interrupt_driver("shear_cell", "--out " + dir.string() + sets,
                                                  dir.string() + ".log", marker);
    INFO(first.log);
    REQUIRE(first.code == 128 + SIGTERM); // stopped by the signal, not finished
    REQUIRE(first.log.find("checkpoint written") != std::string::npos);
    REQUIRE(fs::exists(dir / "checkpoint.bin"));
    // A corrupt copy is refused with a clear error.
    const fs::path bad = fs::temp_directory_path() / ("dem_shear_" + name + "_bad");
    fs::remove_all(bad);
    fs::create_directories(bad);
    fs::copy_file(dir / "checkpoint.bin", bad / "checkpoint.bin");
    fs::resize_file(bad / "checkpoint.bin", fs::file_size(bad / "checkpoint.bin") - 100);
    const auto refused =
        dem_test::run_driver("shear_cell", "--restart " + bad.string(), bad.string() + ".log");
    CHECK(refused.code == 2);
    CHECK(refused.log.find("truncated or corrupt") != std::string::npos);

    restart_matches(dir, dir.string() + ".log2");
  }
  // A restart of the finished run runs no step: its final measurements (contacts, the force
  // network) read the forces of the checkpoint, the last step's (they were once all zeros).
  const fs::path end = fs::temp_directory_path() / ("dem_shear_" + name + "_end");
  fs::remove_all(end);
  fs::copy(full_dir, end, fs::copy_options::recursive);
  restart_matches(end, end.string() + ".log");
  return full;
}
} // namespace

TEST_CASE("SIGTERM writes a checkpoint; --restart continues to a bit-identical result") {
  // Interrupted in each phase: right after start-up (compression) and right after the cell has
  // been compressed (shear). The marker is a log line, so the phase does not depend on how fast
  // the machine is.
  check_restart("restart",
                small + " --set wall_speed=0.3 --set shear_strain=0.6 --set "
                        "checkpoint_strain=0.25 --set transient_strain=0.2",
                {"wall particles", "compressed to sigma"});
}

// With a prune margin other than the default, which the checkpoint carries with the pruned list.
TEST_CASE("implicit lubrication restarts bit-identically (its damping terms are checkpointed)") {
  check_restart("restart_implicit",
                small + " --set model=lubricated --set viscosity=0.5 --set "
                        "prune_margin_of_skin=0.05 --set "
                        "lubrication_integrator=implicit --set wall_speed=0.3 --set "
                        "shear_strain=0.3 --set checkpoint_strain=0.1 --set transient_strain=0.1",
                {"compressed to sigma"});
}

// The far field's held forces, their age and the split lists are in the checkpoint, shell by
// shell: interrupted (at whichever step of the holds the signal lands), the run goes on exactly as
// the unbroken one.
TEST_CASE(
    "a held far field restarts bit-identically (its held forces and their age are checkpointed)") {
  const auto full = check_restart(
      "restart_far",
      small + " --set model=lubricated --set viscosity=0.05 --set far_field_every=4 "
              "--set wall_speed=0.3 --set shear_strain=0.3 --set checkpoint_strain=0.1 "
              "--set transient_strain=0.1",
      {"compressed to sigma"});
  CHECK(full["far_field_every"] == 4); // the run held its far field
  CHECK(full["far_field_gap"] == 0.0); // beyond contact, the default
  // In four shells (the default far_field_shells), the wider held longer.
  REQUIRE(full["far_field"].size() == 4);
  for (std::size_t s = 1; s < 4; ++s)
    CHECK(full["far_field"][s]["every"] > full["far_field"][s - 1]["every"]);
}

// far_field_gap = "gap_min" is the case's gap_min (here its default <d>/10, <d> = 1.25 mm), and
// the summary echoes the name among the parameters, so that --from and --restart read it back.
TEST_CASE("far_field_gap = gap_min holds the far field beyond the case's gap_min") {
  const auto s =
      run_cell("far_gap_min", small + " --set model=lubricated --set viscosity=0.05 "
                                      "--set far_field_every=4 --set "
                                      "far_field_gap=gap_min --set wall_speed=0.3 "
                                      "--set shear_strain=0.05 --set transient_strain=0");
  CHECK(s["far_field_every"] == 4);
  CHECK(s["far_field_gap"].get<double>() == dem_test::within(1.25e-4, 1e-12));
  CHECK(s["parameters"]["far_field_gap"] == "gap_min");
  // A new run from its checkpoint reads the name back from the checkpoint's parameters.
  const fs::path src = fs::temp_directory_path() / "dem_shear_far_gap_min";
  const fs::path dir = fs::temp_directory_path() / "dem_shear_far_gap_min_from";
  fs::remove_all(dir);
  const auto r = dem_test::run_driver(
      "shear_cell",
      fmt::format("--from {} --out {} --set shear_strain=0.02 --set transient_strain=0",
                  src.string(), dir.string()),
      dir.string() + ".log");
  REQUIRE_MESSAGE(r.code == 0, r.log);
  const auto from = json::parse(std::ifstream(dir / "summary.json"));
  CHECK(from["far_field_gap"].get<double>() == dem_test::within(1.25e-4, 1e-12));
  CHECK(from["parameters"]["far_field_gap"] == "gap_min");
}

TEST_CASE("--from starts a new run from a sheared state with another dt and integrator") {
  // Source: a short lubricated run; its last checkpoint is written at its end (in shear).
  const std::string base = small + " --set model=lubricated --set viscosity=0.05 --set "
                                   "wall_speed=0.3 --set shear_strain=0.2 --set transient_strain=0";
  const auto src = run_cell("from_source", base);
  const fs::path src_dir = fs::temp_directory_path() / "dem_shear_from_source";
  const fs::path dir = fs::temp_directory_path() / "dem_shear_from_new";
  fs::remove_all(dir);
  const double dt = src["dt"].get<double>() / 2;
  const auto r = dem_test::run_driver(
      "shear_cell",
      fmt::format("--from {} --out {} --set dt={} --set lubrication_integrator=implicit --set "
                  "shear_strain=0.1 --set transient_strain=0",
                  src_dir.string(), dir.string(), dt),
      dir.string() + ".log");
  REQUIRE_MESSAGE(r.code == 0, r.log);
  const auto s = json::parse(std::ifstream(dir / "summary.json"));
  CHECK(s["dt"].get<double>() == dem_test::within(dt, 1e-12));
  CHECK(s["parameters"]["lubrication_integrator"] == "implicit");
  // The new run starts exactly where the source ended (its last step and clock), and 0.1 strain
  // later h is still the source's to within what dilatancy moves it in that strain at eta =
  // 0.05 Pa s and its fluctuation (here 1.4e-3; bound 1%: a wall that did not carry over would
  // move it by >10%).
  CHECK(r.log.find(fmt::format("new run from the state at step {},",
                               src["steps"].get<std::int64_t>())) != std::string::npos);
  CHECK(s["final"]["h"].get<double>() == dem_test::within(src["final"]["h"].get<double>(), 0.01));
  // The scene cannot be changed, only how it is run.
  const auto bad = dem_test::run_driver(
      "shear_cell",
      fmt::format("--from {} --out {} --set particles=900", src_dir.string(), dir.string()),
      dir.string() + ".bad.log");
  CHECK(bad.code == 2);
  CHECK(bad.log.find("--set particles=900: allowed: one of dt") != std::string::npos);
}

TEST_CASE("stability: eta = 1e4 cP runs at the lubrication-limited default dt; bad dt is refused") {
  std::string log;
  // One scene, both integrators: eta = 10 Pa s, prepared at eta = 0.01 Pa s (film drainage at
  // 10 Pa s makes compression creep for ~1e6 steps) and sheared at u_h = 0.1 m/s with a ramp (at
  // 0.3 m/s the viscous stress, ~30 sigma, presses this dense packing's soft spheres past 0.1 R:
  // physics, not dt). Each run must stay finite and within the watchdog's bounds (no overlap
  // > 0.1 R, no runaway kinetic energy, no particle out of the cell).
  const std::string scene = small + " --set model=lubricated --set viscosity=10 --set "
                                    "wall_speed=0.1 --set wall_speed_ramp=0.05 --set "
                                    "shear_strain=0.2 --set transient_strain=0 --set "
                                    "compression_viscosity=0.01";
  // Explicit: the lubrication limit 2 m*/(12 c) (~1.2e-6 s for the smallest pair) binds below
  // the contact limit; the default dt is half of it.
  const auto s = run_cell("eta_max", scene, 0, &log);
  CHECK(log.find("lubrication binds") != std::string::npos);
  CHECK(std::isfinite(mean(s, "mu_eff")));
  CHECK(s["dt"].get<double>() < 1e-6);
  // Implicit: no lubrication limit; dt = 0.1 t_c (the setting BENCHMARKS.md recommends at this
  // eta: 0.04% in mu_eff), 20x the explicit default.
  const auto i =
      run_cell("eta_max_implicit",
               scene + " --set lubrication_integrator=implicit --set dt_fraction=0.1", 0, &log);
  CHECK(log.find("lubrication 2 m*/sum(c) = inf s; contact binds") != std::string::npos);
  CHECK(std::isfinite(mean(i, "mu_eff")));
  CHECK(i["dt"].get<double>() > 10 * s["dt"].get<double>());
  run_cell("dt_too_big", small + " --set dt=1e-4", 2, &log);
  CHECK(log.find("dt = 0.0001 s is above the stable step") != std::string::npos);
}

TEST_CASE("the watchdog stops a run with step, particles, quantity and a suggested dt") {
  std::string log;
  // An overlap limit far below the ~1e-3 R of sigma = 200 Pa must trip at the first sample.
  run_cell("watchdog",
           small + " --set wall_speed=0.3 --set shear_strain=0.2 --set transient_strain=0.05 "
                   "--set max_overlap=1e-6",
           3, &log);
  CHECK(log.find("overlap by") != std::string::npos);
  CHECK(log.find("try dt =") != std::string::npos);
  CHECK(fs::exists(fs::temp_directory_path() / "dem_shear_watchdog" / "checkpoint.bin"));
}

TEST_CASE("what a scene does not need is compiled out: eta = 0 runs the dry kernel") {
  // A lubricated case at eta = 0 has no viscous force at all, so it is the dry case: the driver
  // runs the dry model (contact-range pair list, no lubrication kernel) and every measured
  // number must equal the dry run's exactly. mu_p = 0 selects the model without tangential
  // history and rotation (its equivalence to HertzMindlin at mu_p = 0 is tested in test_hertz).
  const std::string sets = small + " --set shear_strain=0.2 --set transient_strain=0";
  std::string log;
  auto dry = run_cell("skip_dry", sets);
  auto wet = run_cell("skip_eta0", sets + " --set model=lubricated --set viscosity=0", 0, &log);
  CHECK(log.find("model lubricated at eta = 0: dry") != std::string::npos);
  for (const char* k : {"mu_eff", "phi", "Z_c", "tau_c", "h"})
    CHECK(dry[k]["mean"].get<double>() == wet[k]["mean"].get<double>());
  run_cell("skip_mu0", sets + " --set friction=0", 0, &log);
  CHECK(log.find("model dry, frictionless") != std::string::npos);
}
