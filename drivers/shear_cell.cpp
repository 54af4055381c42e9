// shear_cell [CASE.toml] --out DIR [--set key=value ...]
// The plane-shear cell of Man, Feng & Hill: free spheres between two rough walls of glued spheres,
// periodic in x and y. The bottom wall carries the normal stress sigma and moves in z only; the top
// wall moves in x at u_h. After compression to sigma the cell is sheared to the asked strain, with
// measurements on their own cadence; see README.md for every key, output file and definition.
#include "case_input.hpp"
#include "core/contacts.hpp"
#include "core/engine.hpp"
#include "core/io/checkpoint.hpp"
#include "core/io/vtu.hpp"
#include "core/statistics.hpp"
#include "shear_params.hpp"
#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>

using namespace dem;
using namespace dem::shear;
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

// ---- geometry -------------------------------------------------------------------------------
struct Cell {
  double lx, ly, d_mean, area;
  std::size_t n_free;
};

// Volume of the part of a sphere (centre z c, radius r) inside the slab a <= z <= b.
double sphere_in_slab(double c, double r, double a, double b) {
  const double u1 = std::max(a, c - r) - c, u2 = std::min(b, c + r) - c;
  if (u2 <= u1) return 0;
  auto prim = [r](double u) { return r * r * u - u * u * u / 3; };
  return M_PI * (prim(u2) - prim(u1));
}

template <class T>
void rough_wall(Particles<T>& p, std::mt19937_64& rng, const Params& prm, const Cell& c,
                double z_inner, double direction, int body) {
  // Glued spheres on a triangular lattice of spacing <= <d> (they may overlap: a body's own
  // particles never interact), so the largest hole between three of them is too small for a
  // free sphere to pass; roughness comes from
  // sizes drawn from the flow's distribution and centre heights spread over
  // wall_layer_thickness * d_max behind the inner face.
  std::uniform_real_distribution<double> u(0, 1), d(prm["diameter_min"], prm["diameter_max"]);
  // Spacing below sqrt(3) d_min keeps the hole (circumradius s/sqrt(3) minus the smallest wall
  // radius) narrower than the smallest free sphere, whatever the size spread.
  const double spacing = std::min((prm["diameter_min"] + prm["diameter_max"]) / 2,
                                  0.9 * std::sqrt(3.0) * prm["diameter_min"]);
  const int nx = std::max(1, int(std::ceil(c.lx / spacing)));
  int ny = std::max(2, int(std::ceil(c.ly / (spacing * std::sqrt(3.0) / 2))));
  ny += ny % 2; // an even number of rows keeps the lattice periodic in y
  const double sx = c.lx / nx, sy = c.ly / ny;
  const double band = prm["wall_layer_thickness"] * prm["diameter_max"];
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double r = d(rng) / 2;
      const double z = z_inner - direction * (prm["diameter_max"] / 2 + u(rng) * band);
      p.add(T((i + 0.5 * (j % 2)) * sx), T((j + 0.5) * sy), T(z), T(r), T(prm["density"]), 0, body);
    }
}

// ---- measurements ---------------------------------------------------------------------------
struct Sample {
  double t, strain, h, phi, sigma_top, sigma_bottom, tau_top, tau_bottom, mu_eff, tau_c, tau_v, z_c,
      phi_nr, f_rattler, t_g, gamma_bulk, profile_r2, kinetic;
};
const char* sample_header =
    "t,strain,h,phi,sigma_top,sigma_bottom,tau_top,tau_bottom,mu_eff,tau_c,tau_v,Z_c,phi_NR,F,T_g,"
    "gamma_dot_bulk,profile_r2,kinetic_energy";

template <class E>
struct Measure {
  const Params& prm;
  Cell cell;
  std::vector<int> contacts; // per storage slot, of the last measurement
  // The last measurement's velocity profile: per bin of (z - z_b)/h the sum of the free
  // particles' u_x (bins values), then their count (bins values).
  std::vector<double> profile;
  int bins = 20;

  std::pair<double, double> wall_planes(const E& e) const { // mean centre heights of the walls
    double s[2] = {0, 0}, n[2] = {0, 0};
    const auto& p = e.particles;
    for (std::size_t k = 0; k < p.size(); ++k)
      if (p.body[k] >= 0) s[p.body[k]] += p.z[k], n[p.body[k]] += 1;
    return {s[0] / n[0], s[1] / n[1]};
  }

  Sample operator()(const E& e, double strain) {
    const auto& p = e.particles;
    Sample s{};
    s.t = e.time, s.strain = strain;
    const auto [zb, zt] = wall_planes(e);
    s.h = zt - zb;
    const double A = cell.area;
    s.sigma_bottom = -double(e.bodies[0].force[2]) / A;
    s.sigma_top = double(e.bodies[1].force[2]) / A;
    s.tau_bottom = double(e.bodies[0].force[0]) / A;
    s.tau_top = -double(e.bodies[1].force[0]) / A;
    // mu_eff = tau / sigma with the imposed sigma: the measured wall normal stress averages to it
    // but fluctuates with the loaded wall's motion, which would bias a ratio of two noisy numbers.
    s.mu_eff = (s.tau_top + s.tau_bottom) / (2 * prm["normal_stress"]);
    // Contact and viscous x-forces between wall particles and free particles, per area, signed as
    // the shear stress on each wall, averaged over the two walls (paper's tau_c,d and tau_v,d).
    contacts.assign(p.size(), 0);
    double wall_x[2][2] = {{0, 0}, {0, 0}}; // [channel][wall]
    for_each_interaction(e, [&](const auto& r) {
      if (r.plane) return;
      const int ba = p.body[r.a], bb = p.body[r.b];
      if (r.channel == 0 && r.overlap > 0) ++contacts[r.a], ++contacts[r.b];
      if ((ba >= 0) == (bb >= 0)) return;
      const int wall = ba >= 0 ? ba : bb;
      const double fx_on_wall = ba >= 0 ? double(r.force.x) : -double(r.force.x);
      wall_x[r.channel][wall] += fx_on_wall;
    });
    s.tau_c = (wall_x[0][0] - wall_x[0][1]) / (2 * A);
    s.tau_v = E::channels > 1 ? (wall_x[1][0] - wall_x[1][1]) / (2 * A) : 0.0;
    // Bulk: the slab 3 <d> away from each wall's centre plane.
    const double a = zb + 3 * cell.d_mean, b = zt - 3 * cell.d_mean, slab = A * (b - a);
    double solid = 0, solid_nr = 0, n_contacts = 0, kinetic = 0;
    std::vector<double> bin_ux(std::size_t(bins), 0), bin_n(std::size_t(bins), 0);
    std::vector<double> slab_z, slab_u[3]; // the bulk slab's heights and velocities, for T_g
    for (std::size_t k = 0; k < p.size(); ++k) {
      if (p.body[k] >= 0) continue;
      const double v = sphere_in_slab(p.z[k], p.radius[k], a, b);
      solid += v;
      if (contacts[k] > 1) solid_nr += v;
      n_contacts += contacts[k];
      const auto bk = stats::bin_of(p.z[k], zb, zt, bins);
      bin_ux[bk] += p.vx[k], bin_n[bk] += 1;
      kinetic += 0.5 * p.mass[k] * (p.vx[k] * p.vx[k] + p.vy[k] * p.vy[k] + p.vz[k] * p.vz[k]);
      if (p.z[k] < a || p.z[k] > b) continue;
      slab_z.push_back(p.z[k]);
      slab_u[0].push_back(p.vx[k]), slab_u[1].push_back(p.vy[k]), slab_u[2].push_back(p.vz[k]);
    }
    s.phi = solid / slab;
    s.phi_nr = solid_nr / slab;
    s.f_rattler = (s.phi - s.phi_nr) / s.phi;
    s.z_c = n_contacts / double(cell.n_free);
    s.kinetic = kinetic;
    // Granular temperature: the bulk slab's velocity fluctuations about each bin's fitted
    // straight line u(z), per component (a bin's own mean would add the shear across it).
    double fluct = 0;
    for (const auto& u : slab_u)
      fluct += stats::variance_about_local_lines(slab_z, u, zb, zt, bins) / 3;
    const double gamma = prm["wall_speed"] / s.h;
    s.t_g = gamma > 0 && std::isfinite(fluct)
                ? s.phi * fluct / (gamma * gamma * cell.d_mean * cell.d_mean)
                : 0;
    // Bulk shear rate: slope of u_x over the central half of the gap, and its linearity R^2.
    std::vector<double> zc, ux;
    for (int k = bins / 4; k < bins - bins / 4; ++k)
      if (bin_n[std::size_t(k)] > 0)
        zc.push_back((k + 0.5) / bins * s.h),
            ux.push_back(bin_ux[std::size_t(k)] / bin_n[std::size_t(k)]);
    if (zc.size() >= 3) std::tie(s.gamma_bulk, s.profile_r2) = stats::linear_fit(zc, ux);
    profile.resize(2 * std::size_t(bins));
    for (std::size_t k = 0; k < std::size_t(bins); ++k)
      profile[k] = bin_ux[k], profile[std::size_t(bins) + k] = bin_n[k];
    return s;
  }
};

// ---- watchdog -------------------------------------------------------------------------------
// At every sample: a non-finite state, an overlap above max_overlap of the smaller radius, kinetic
// energy above 100 times that of all free particles moving at the fastest wall speed, or a free
// particle beyond a wall stops the run with the step, the particle, the quantity and a smaller dt
// to try; the last checkpoint is left as it was.
template <class E>
void watchdog(const E& e, const Params& prm, double kinetic, double kinetic_scale) {
  const auto& p = e.particles;
  auto stop = [&](const std::string& what) {
    throw std::runtime_error(
        fmt::format("step {} (t = {:.6g} s): {}; the last checkpoint is kept; try dt = {:.3g} s "
                    "(now {:.3g} s)",
                    e.step_count, e.time, what, double(e.dt) / 4, double(e.dt)));
  };
  double z_low = inf, z_high = -inf;
  for (std::size_t k = 0; k < p.size(); ++k) {
    if (!std::isfinite(p.x[k]) || !std::isfinite(p.y[k]) || !std::isfinite(p.z[k]) ||
        !std::isfinite(p.vx[k]) || !std::isfinite(p.vy[k]) || !std::isfinite(p.vz[k]))
      stop(fmt::format("particle {} has a non-finite position or velocity", p.id[k]));
    if (p.body[k] == 0) z_low = std::min(z_low, double(p.z[k]));
    if (p.body[k] == 1) z_high = std::max(z_high, double(p.z[k]));
  }
  // Free particles may nestle into the rough walls' holes; beyond d_max past the outermost glued
  // centre they have gone through.
  z_low -= prm["diameter_max"], z_high += prm["diameter_max"];
  for (std::size_t k = 0; k < p.size(); ++k)
    if (p.body[k] == free_body && (p.z[k] < z_low || p.z[k] > z_high))
      stop(fmt::format(
          "particle {} at z = {:.6g} m has left the cell through a wall ({:.6g} .. {:.6g} m)",
          p.id[k], double(p.z[k]), z_low, z_high));
  if (kinetic > 100 * kinetic_scale)
    stop(fmt::format(
        "kinetic energy {:.3g} J is over 100 times {:.3g} J (all particles at the wall speed)",
        kinetic, kinetic_scale));
  const double limit = prm["max_overlap"];
  for_each_interaction(e, [&](const auto& r) {
    if (r.plane || r.channel != 0) return;
    const double rmin = std::min(p.radius[r.a], p.radius[r.b]);
    if (r.overlap > limit * rmin)
      stop(fmt::format(
          "particles {} and {} overlap by {:.3g} of the smaller radius (limit max_overlap = {})",
          r.a_id, r.b_id, r.overlap / rmin, limit));
  });
}

// ---- the run: everything a checkpoint must capture to continue bit-identically --------------
struct RunState {
  std::string phase = "compression"; // then "shear"
  long calm = 0;                     // compression: consecutive settled checks
  double t_compress_max = 0, t0 = 0, h_start = 0;
  std::int64_t shear_step = 0;
  std::vector<Sample> samples;
  std::vector<double> profiles; // per sample, its velocity profile (Measure::profile)
  std::vector<std::pair<double, std::string>> snapshots;
  // Wall time of the run so far: what earlier processes spent (from the checkpoint) plus this one.
  double wall_before_s = 0;
  std::int64_t rebuilds_before = 0; // list rebuilds of earlier processes (from the checkpoint)
  std::int64_t prunes_before = 0;   // and prunes
  std::chrono::steady_clock::time_point wall_start = std::chrono::steady_clock::now();
  double wall_s() const {
    return wall_before_s +
           std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  }
};

volatile std::sig_atomic_t stop_signal = 0;
extern "C" void on_stop_signal(int sig) { stop_signal = sig; }

Cell cell_of(const Params& prm) {
  const auto n_free = std::size_t(prm["particles"]);
  const double dmin = prm["diameter_min"], dmax = prm["diameter_max"];
  const double mean_d3 = dmax > dmin ? (std::pow(dmax, 4) - std::pow(dmin, 4)) / (4 * (dmax - dmin))
                                     : dmin * dmin * dmin;
  Cell cell{prm["length_x"], prm["length_y"], (dmin + dmax) / 2, 0, n_free};
  if (cell.lx == 0)
    cell.lx =
        double(n_free) * M_PI / 6 * mean_d3 / (prm["fill_fraction"] * cell.ly * prm["height"]);
  cell.area = cell.lx * cell.ly;
  return cell;
}

template <class E>
void write_checkpoint(const fs::path& dir, const Params& prm, E& e, const RunState& st) {
  io::CheckpointWriter w;
  io::save_engine(w, e);
  std::vector<double> flat;
  for (const auto& smp : st.samples)
    flat.insert(flat.end(), &smp.t, &smp.t + sizeof(Sample) / sizeof(double));
  w.array(flat);
  w.array(st.profiles);
  json h;
  h["parameters"] = prm.to_json();
  h["box"] = {{"lower", e.box.lower}, {"upper", e.box.upper}, {"periodic", e.box.periodic}};
  h["state"] = {{"phase", st.phase},
                {"calm", st.calm},
                {"t_compress_max", st.t_compress_max},
                {"t0", st.t0},
                {"h_start", st.h_start},
                {"shear_step", st.shear_step},
                {"profiles", true}, // the samples' profiles follow the samples
                {"snapshots", st.snapshots},
                {"wall_s", st.wall_s()},
                {"list_rebuilds", st.rebuilds_before + e.neighbors.rebuild_count()},
                {"list_prunes", st.prunes_before + e.neighbors.prune_count()}};
  w.save(dir / "checkpoint.bin", h);
}

template <class E>
void read_checkpoint(io::CheckpointReader& r, E& e, RunState& st) {
  io::load_engine(r, e);
  std::vector<double> flat;
  r.array(flat);
  constexpr std::size_t width = sizeof(Sample) / sizeof(double);
  for (std::size_t k = 0; k + width <= flat.size(); k += width) {
    Sample smp;
    std::copy(flat.begin() + long(k), flat.begin() + long(k + width), &smp.t);
    st.samples.push_back(smp);
  }
  const auto& h = r.header();
  if (h["state"].value("profiles", false)) r.array(st.profiles);
  for (int a = 0; a < 3; ++a) {
    e.box.lower[a] = h["box"]["lower"][a].get<typename E::real>();
    e.box.upper[a] = h["box"]["upper"][a].get<typename E::real>();
    e.box.periodic[a] = h["box"]["periodic"][a].get<bool>();
  }
  const auto& s = h["state"];
  st.phase = s["phase"], st.calm = s["calm"], st.t_compress_max = s["t_compress_max"],
  st.t0 = s["t0"];
  st.h_start = s["h_start"], st.shear_step = s["shear_step"];
  st.snapshots = s["snapshots"].get<std::vector<std::pair<double, std::string>>>();
  st.wall_before_s = s.value("wall_s", 0.0);
  st.rebuilds_before = s.value("list_rebuilds", std::int64_t(0));
  st.prunes_before = s.value("list_prunes", std::int64_t(0));
}

void write_sample(std::ostream& ts, const Sample& smp) {
  const double* v = &smp.t;
  ts << fmt::format("{}\n", fmt::join(v, v + sizeof(Sample) / sizeof(double), ","));
}

// The lubrication's gap_min (m): the key, or <d>/10.
double gap_min_of(const Params& prm, double d_mean) {
  return prm["gap_min"] > 0 ? prm["gap_min"] : d_mean / 10;
}

// far_field_gap (m): the key, or gap_min where it names it.
double far_gap_of(const Params& prm, double d_mean) {
  return prm["far_field_gap"] == far_gap_is_gap_min ? gap_min_of(prm, d_mean)
                                                    : prm["far_field_gap"];
}

// The case's lubrication (paper Eq. 4) at viscosity `eta` (Pa s).
template <class T>
PitoisLubrication<T> lubrication_of(const Params& prm, double d_mean, double eta) {
  PitoisLubrication<T> lub;
  lub.viscosity = T(eta);
  lub.gap_min = T(gap_min_of(prm, d_mean));
  lub.gap_max = T(prm["gap_max"] > 0 ? prm["gap_max"] : d_mean);
  lub.coating_volume = T(prm["coating_volume"]);
  lub.tangential = prm.flag("lubrication_tangential") ? T(1) : T(0);
  return lub;
}

// The explicit lubrication limit 2 m*/sum(c) for the smallest pair with 12 neighbours at a gap
// `gap` (PitoisLubrication::explicit_limit_s) at viscosity `eta`, for the thickest film: G_f <= 1
// taken as 1 (an infinite coating volume), so that it bounds the step for any coating. Infinite
// without viscosity.
double lubrication_limit(const Params& prm, double d_mean, double gap, double eta) {
  auto lub = lubrication_of<double>(prm, d_mean, eta);
  lub.coating_volume = inf;
  return lub.explicit_limit_s(prm["diameter_min"], prm["density"], gap);
}

// The time step: the case's dt, or the default, checked against the stable step it prints.
double choose_dt(const Params& prm, double d_mean, bool lubricated) {
  const double dmin = prm["diameter_min"], rho = prm["density"];
  // Stable time step (PHYSICS.md, time-step limits). Contact: the Hertz contact time t_c of the
  // smallest pair at the fastest expected impact (twice the faster of u_h and the compression
  // speed); velocity Verlet is refused above 0.2 t_c. Lubrication: explicit viscous damping is
  // stable for dt < 2 m*/c, c the faster mode's coefficient (G_f <= 1) summed over the 12
  // neighbours a sphere can have at gap_min (lubrication_limit); the default takes half of it.
  // The implicit integrator (core/implicit_damping.hpp) has no such limit.
  const double e_star =
      prm["youngs_modulus"] / (2 * (1 - prm["poisson_ratio"] * prm["poisson_ratio"]));
  const double m_min = rho * M_PI / 6 * dmin * dmin * dmin, r_star = dmin / 4;
  const double v_impact = 2 * std::max(prm["wall_speed"], prm["compression_speed"]);
  const double delta_max =
      std::pow(15 * (m_min / 2) * v_impact * v_impact / (16 * e_star * std::sqrt(r_star)), 0.4);
  const double t_contact = 2.9433 * delta_max / v_impact;
  double dt_lubrication = inf;
  // Backward Euler (lubrication_integrator = implicit) is stable at any dt: no lubrication limit.
  if (lubricated && prm.text.at("lubrication_integrator") == "explicit")
    dt_lubrication = lubrication_limit(prm, d_mean, 0, prm["viscosity"]);
  const double dt_limit = std::min(0.2 * t_contact, dt_lubrication);
  const double dt_default = std::min(prm["dt_fraction"] * t_contact, 0.5 * dt_lubrication);
  const double dt = prm["dt"] > 0 ? prm["dt"] : dt_default;
  fmt::print("shear_cell: stable step: contact 0.2 t_c = {:.3g} s (t_c = {:.3g} s at {:.3g} m/s), "
             "lubrication "
             "2 m*/sum(c) = {:.3g} s; {} binds\n",
             0.2 * t_contact, t_contact, v_impact, dt_lubrication,
             dt_lubrication < 0.2 * t_contact ? "lubrication" : "contact");
  if (dt > dt_limit && !prm.flag("force_dt"))
    throw InputError(
        fmt::format("dt = {:.3g} s is above the stable step {:.3g} s; allowed: dt <= {:.3g} s "
                    "(or force_dt = true to run anyway)",
                    dt, dt_limit, dt_limit));
  fmt::print("shear_cell: dt = {:.3g} s = {:.3g} t_c\n", dt, dt / t_contact);
  return dt;
}

// The far field (Engine::far_field) from far_field_every, far_field_gap and far_field_shells:
// the shells held_shells (core/far_shell.hpp) makes, each hold K dt held to the explicit
// lubrication limit at the shell's gap (lubrication_limit; at gap_min for any gap below it), as
// choose_dt holds dt to it at gap_min. Shell 0 starts at the far gap, shell s at 2^s max(far gap,
// gap_min) (below gap_max): at 2, 4 and 8 gap_min the limit is 1.4, 2.3 and 6.1 times gap_min's
// for the default gap_min = <d>/10 (mostly the tangential term's ln(R*/delta)), so a hold lags a
// smaller force. Shell 0 is held for the case's far_field_every, or by default (0, auto) for the
// largest K <= 8 within half its limit, as the default dt takes half the limit at gap_min. Where
// lubrication sets dt (K_0 = 1), auto holds only the wider shells; it holds none for a dry model,
// the implicit integrator or an unpruned list (Engine::far_field_block). Four shells (the
// default) under auto, against every step from the same state (tools/time_vs_error.py part D):
// mu_eff -0.5% and phi -0.03% at eta = 0.1 Pa s (one shell: -0.4%, -0.02%), no change at 0.3 and
// 1 Pa s, where one shell held at 0.3 and none at 1, and +0.6% at 0.03, within that flow's noise
// floor (1.0%); the held wider shells (K up to 48) make it the cheaper (BENCHMARKS.md session
// 20). The viscosity is the larger of the two phases' (compression_viscosity prepares the
// packing). The default far gap is contact: against gap_min it holds the same K at eta = 0.03-1
// Pa s, changes mu_eff and phi as little (at eta = 0.1 Pa s, K = 8: -0.4% and -0.02%, gap_min
// -0.5% and -0.04%) and costs 10-16% less (its every-step list holds the contacts alone); gap_min
// holds longer past the limit (K dt = 1.75 limits at eta = 1 Pa s, where contact failed), which
// auto's half never reaches (tools/time_vs_error.py part D, BENCHMARKS.md sessions 17, 19 and 20).
template <class T, class Model>
void set_far_field(const Params& prm, Engine<T, Model>& e, double d_mean) {
  static_assert(max_far_field_shells == NeighborList<T>::max_far_shells);
  const double every = prm["far_field_every"], shells = prm["far_field_shells"];
  if (every != std::floor(every))
    throw InputError(
        fmt::format("far_field_every = {}; allowed: an integer >= 0 (0: auto)", every));
  if (shells != std::floor(shells))
    throw InputError(fmt::format("far_field_shells = {}; allowed: an integer, 1 to {}", shells,
                                 NeighborList<T>::max_far_shells));
  const double gap_min = gap_min_of(prm, d_mean), far_gap = far_gap_of(prm, d_mean);
  const double gap_max = double(e.model.max_gap());
  if (gap_max > 0 && !(T(far_gap) < e.model.max_gap())) // as stored (a float may round up)
    throw InputError(fmt::format("far_field_gap = {:.4g} m is not below gap_max = {:.4g} m; "
                                 "allowed: 0 <= far_field_gap < gap_max, or \"gap_min\"",
                                 far_gap, gap_max));
  e.far_field.clear();
  if (every == 1) return; // every pair at every step
  // Auto holds none where the engine cannot run a far field; a case's hold is refused there.
  if (every == 0 && e.far_field_block() != FarFieldBlock::none) return;
  input::refuse_far_field(e, {fmt::format("far_field_every = {}", every), "0 or 1",
                              "model = lubricated with viscosity > 0", "lubrication_integrator",
                              "prune_margin_of_skin"});
  // The viscosity of either phase, the larger (compression_viscosity: the preparation's).
  const double eta = std::max(prm["viscosity"], prm["compression_viscosity"]);
  const double dt = double(e.dt);
  const auto limit_at = [&](double gap) { return lubrication_limit(prm, d_mean, gap, eta); };
  e.far_field = held_shells<T>(far_gap, gap_min, gap_max, int(shells), int(every), dt, limit_at);
  // A case's hold is refused where shell 0 (its ratio is 1: K = far_field_every) passes its
  // limit, and so is within it every wider shell (held_shells). The limit is the one at gap_min
  // for any far gap below it: only a far gap above gap_min widens it.
  for (std::size_t s = 0; s < e.far_field.size(); ++s) {
    const double gap = double(e.far_field[s].gap), limit = limit_at(gap);
    const int k = e.far_field[s].every;
    // Six digits: tests read the hold against the limit from these lines.
    fmt::print("shear_cell: far {} beyond a gap of {:.3g} m held for {} steps ({:.6g} s; the "
               "limit is {:.6g} s)\n",
               s == 0 ? std::string("field") : fmt::format("shell {}", s), gap, k, k * dt, limit);
    if (s == 0 && every > 1 && k * dt > limit && !prm.flag("force_dt"))
      throw InputError(fmt::format(
          "far_field_every = {}: far_field_every dt = {:.3g} s is above the explicit lubrication "
          "limit {:.3g} s at a gap of {:.3g} m (far_field_gap = {:.3g} m, gap_min = {:.3g} m); "
          "allowed: far_field_every <= {}, or a far_field_gap above gap_min (or force_dt = true "
          "to run anyway)",
          k, k * dt, limit, std::max(gap, gap_min), far_gap, gap_min,
          std::max(1, int(std::floor(limit / dt)))));
  }
}

template <class T, class Model>
void build_scene(const Params& prm, Engine<T, Model>& e, const Cell& cell, RunState& st) {
  std::mt19937_64 rng{static_cast<std::uint64_t>(prm["seed"])};
  const std::size_t n_free = cell.n_free;
  const double dmin = prm["diameter_min"], dmax = prm["diameter_max"], rho = prm["density"];
  const double d_mean = cell.d_mean;
  // Free particles on a stretched FCC lattice with nearest-neighbour distance >= d_max (no
  // overlap), in a column starting one wall band above the bottom wall; the loaded wall then
  // compresses it.
  const double a_fcc = dmax * std::sqrt(2.0) * 1.001;
  const int nx = int(cell.lx / a_fcc), ny = int(cell.ly / a_fcc);
  if (nx < 1 || ny < 1)
    throw InputError(
        fmt::format("length_x = {:.4g} m or length_y = {:.4g} m is below one lattice cell "
                    "{:.4g} m; allowed: both >= {:.4g} m",
                    cell.lx, cell.ly, a_fcc, a_fcc));
  const double ax = cell.lx / nx, ay = cell.ly / ny;
  const std::size_t per_layer = std::size_t(nx) * std::size_t(ny) * 2; // sites per lattice layer
  const double az = a_fcc / 2;
  const double band = prm["wall_layer_thickness"] * dmax;
  const double z_floor = band + dmax; // bottom wall's inner face
  std::uniform_real_distribution<double> size(dmin, dmax), u(0, 1);
  std::vector<std::array<double, 3>> sites;
  for (std::size_t layer = 0; sites.size() < n_free; ++layer)
    for (int i = 0; i < nx && sites.size() < n_free; ++i)
      for (int j = 0; j < ny && sites.size() < n_free; ++j)
        for (int s = 0; s < 2 && sites.size() < n_free; ++s) {
          const double off = (layer + std::size_t(s)) % 2 ? 0.5 : 0.0;
          sites.push_back({(i + off) * ax, (j + 0.5 * s) * ay + (layer % 2) * 0.25 * ay,
                           z_floor + dmax / 2 + double(layer) * az});
        }
  // The bulk (3 <d> from each wall) must hold particles even after compression to phi ~ 0.6.
  const double column = sites.back()[2] - sites.front()[2];
  const std::size_t n_needed = std::size_t(std::ceil(12 * d_mean / az)) * per_layer / 2;
  if (column < 12 * d_mean)
    throw InputError(fmt::format(
        "particles = {} is too few for L_x = {:.4g} m, L_y = {:.4g} m (a column {:.3g} mm "
        "tall); allowed: particles >= {} for this cell",
        n_free, cell.lx, cell.ly, column * 1e3, n_needed));
  const double z_top_inner = sites.back()[2] + dmax;
  e.box.lower = {T(0), T(0), T(0)};
  e.box.upper = {T(cell.lx), T(cell.ly), T(z_top_inner + band + 2 * dmax)};
  e.box.periodic = {true, true, false};
  for (const auto& s : sites)
    e.particles.add(T(s[0]), T(s[1]), T(s[2]), T(size(rng) / 2), T(rho));
  rough_wall(e.particles, rng, prm, cell, z_floor, +1, 0);
  rough_wall(e.particles, rng, prm, cell, z_top_inner, -1, 1);
  // A small random velocity (1% of the inertial scale sqrt(sigma/rho)) breaks the lattice's
  // symmetry.
  std::normal_distribution<double> jiggle(0, 0.01 * std::sqrt(prm["normal_stress"] / rho));
  for (std::size_t k = 0; k < n_free; ++k)
    e.particles.vx[k] = T(jiggle(rng)), e.particles.vy[k] = T(jiggle(rng)),
    e.particles.vz[k] = T(jiggle(rng));

  // The two glued layers must be apart by more than a diameter (they are, by construction; the
  // guard keeps it so if the construction changes).
  double bottom_top = -inf, top_bottom = inf;
  for (std::size_t k = n_free; k < e.particles.size(); ++k) {
    if (e.particles.body[k] == 0)
      bottom_top = std::max(bottom_top, double(e.particles.z[k] + e.particles.radius[k]));
    if (e.particles.body[k] == 1)
      top_bottom = std::min(top_bottom, double(e.particles.z[k] - e.particles.radius[k]));
  }
  if (!(top_bottom - bottom_top > dmax))
    throw InputError(fmt::format(
        "the walls overlap or nearly touch (gap {:.3g} m); allowed: a gap above d_max = {:.3g} m",
        top_bottom - bottom_top, dmax));
  e.gravity = {T(0), T(0), T(-prm["gravity"])};

  // Walls: 0 = bottom, loaded by sigma and free in z; 1 = top, driven in x (u_h after compression).
  const double sigma = prm["normal_stress"];
  double wall_particle_mass = 0;
  for (std::size_t k = 0; k < e.particles.size(); ++k)
    if (e.particles.body[k] == 0) wall_particle_mass += double(e.particles.mass[k]);
  e.bodies.resize(2);
  e.bodies[0].free_axis = {false, false, true};
  e.bodies[0].mass = T(prm["wall_mass"] > 0 ? prm["wall_mass"] : wall_particle_mass);
  e.bodies[0].external_force = {T(0), T(0), T(sigma * cell.area)};
  e.bodies[0].damping = T(sigma * cell.area / prm["compression_speed"]);

  e.dt = T(choose_dt(prm, d_mean, e.model.max_gap() > 0));
  e.skin = T(prm["skin"] > 0 ? prm["skin"] : 0.2 * d_mean);
  e.prune_margin_of_skin = T(prm["prune_margin_of_skin"]);
  set_far_field(prm, e, d_mean);
  const double reach = NeighborList<T>::cell_range(T(dmax / 2), e.model.max_gap(), e.skin);
  if (cell.lx < 2 * reach || cell.ly < 2 * reach)
    throw InputError(
        fmt::format("length_x = {:.4g} m, length_y = {:.4g} m: the periodic lengths must "
                    "exceed twice the pair-list range {:.4g} m; allowed: both >= {:.4g} m",
                    cell.lx, cell.ly, reach, 2 * reach));
  e.setup();
  st.t_compress_max = 20 * (z_top_inner - z_floor) / prm["compression_speed"];
}

// How a run starts: a new scene (checkpoint null), a continuation of a checkpoint (--restart), or
// a new shear run from a checkpoint's state with some keys changed (--from).
struct Launch {
  io::CheckpointReader* checkpoint = nullptr;
  bool from_state = false;
  bool check_only = false;
};

template <class T, class Model>
int run(const Params& prm, Model model, const fs::path& dir, const std::string& model_name,
        const Launch& how) {
  // From here on a signal is only noted; the run checks it at its next safe point (within 200
  // steps), writes a checkpoint there and exits with 128 + signal.
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGTERM, on_stop_signal);
  Engine<T, Model> e(std::move(model));
  if constexpr (LinearDamping<Model>)
    if (prm.text.at("lubrication_integrator") == "implicit") {
      e.damping_scheme = DampingScheme::backward_euler;
      if (prm["implicit_tolerance"] > 0) e.implicit.tolerance = T(prm["implicit_tolerance"]);
    }
  if constexpr (!LinearDamping<Model>)
    if (prm.text.at("lubrication_integrator") == "implicit")
      fmt::print("shear_cell: note: lubrication_integrator = implicit has no effect: the model is "
                 "dry (no lubrication to integrate)\n");
  const Cell cell = cell_of(prm);
  const std::size_t n_free = cell.n_free;
  const double sigma = prm["normal_stress"], rho = prm["density"], d_mean = cell.d_mean;
  RunState st;
  if (how.checkpoint && !how.from_state) {
    read_checkpoint(*how.checkpoint, e, st);
    e.setup(true);
    fmt::print("shear_cell: restarted from {} at step {} ({} phase)\n",
               (dir / "checkpoint.bin").string(), e.step_count, st.phase);
  } else if (how.checkpoint) {
    read_checkpoint(*how.checkpoint, e, st);
    if (st.phase != "shear")
      throw InputError("--from: the checkpoint is still in compression; allowed: a checkpoint "
                       "written in the shear phase");
    // A new run: the state's clock and wall motion go on, its measurements do not. The lists
    // and forces are rebuilt for the new dt and integrator (one extra history update: close to,
    // not bit-identical with, a continuation).
    e.dt = T(choose_dt(prm, cell.d_mean, e.model.max_gap() > 0));
    e.bodies[1].velocity[0] = T(prm["wall_speed"]); // at speed, even if the state was mid-ramp
    e.prune_margin_of_skin = T(prm["prune_margin_of_skin"]); // the lists are rebuilt
    set_far_field(prm, e, cell.d_mean);
    e.setup();
    st = RunState{};
    st.phase = "new shear";
    fmt::print("shear_cell: new run from the state at step {}, t = {:.6g} s, dt = {:.3g} s\n",
               e.step_count, e.time, double(e.dt));
  } else {
    build_scene(prm, e, cell, st); // every check of the scene (geometry, dt) happens here
  }
  if (how.check_only) return 0;
  fmt::print("shear_cell: model {} ({}), N = {} free + {} wall particles, L_x = {:.4g} mm, L_y = "
             "{:.4g} mm\n",
             model_name, prm.text.at("precision"), n_free, e.particles.size() - n_free,
             cell.lx * 1e3, cell.ly * 1e3);
  fs::create_directories(dir / "snapshots");
  Measure<Engine<T, Model>> measure{prm, cell, {}, {}, 20};
  auto stop_requested = [&] {
    if (!stop_signal) return false;
    write_checkpoint(dir, prm, e, st);
    fmt::print(stderr,
               "shear_cell: signal {} at step {}: checkpoint written; continue with "
               "shear_cell --restart {}\n",
               int(stop_signal), e.step_count, dir.string());
    return true;
  };
  auto snapshot = [&] {
    const auto& p = e.particles;
    std::vector<double> xyz, radius, vel, nc, body;
    measure(e, 0); // refreshes the contact numbers
    for (std::size_t k = 0; k < p.size(); ++k) {
      xyz.insert(xyz.end(), {double(p.x[k]), double(p.y[k]), double(p.z[k])});
      vel.insert(vel.end(), {double(p.vx[k]), double(p.vy[k]), double(p.vz[k])});
      radius.push_back(p.radius[k]), nc.push_back(measure.contacts[k]), body.push_back(p.body[k]);
    }
    const std::string name = fmt::format("snapshots/state_{:06d}.vtu", st.snapshots.size());
    io::write_vtu(
        dir / name, xyz,
        {{"radius", 1, radius}, {"velocity", 3, vel}, {"contacts", 1, nc}, {"body", 1, body}});
    st.snapshots.emplace_back(e.time, name);
    io::write_pvd(dir / "snapshots.pvd", st.snapshots);
  };

  // Compression: until the loaded wall has nearly stopped and carries sigma within 10%.
  const double u_h = prm["wall_speed"];
  if (st.phase == "compression") {
    // The lubricated model's eta is a run-time value: the preparation may use its own.
    // `held_of_it`: the held far forces are of this eta already (a restart in the phase).
    auto set_viscosity = [&](double eta, bool held_of_it) {
      if constexpr (std::is_same_v<Model, Lubricated<T>>) {
        e.model.template get<PitoisLubrication<T>>().viscosity = T(eta);
        if (held_of_it) return;
        // The held far forces are of the old eta: due at the next step.
        for (std::size_t s = 0; s < e.far_field.size(); ++s)
          e.far_age[s] = e.far_field[s].every;
      }
    };
    const bool restarted = how.checkpoint && !how.from_state;
    if (prm["compression_viscosity"] > 0) set_viscosity(prm["compression_viscosity"], restarted);
    auto last_print = std::chrono::steady_clock::now();
    while (e.time < st.t_compress_max) {
      e.run(200);
      const double sb = -double(e.bodies[0].force[2]) / cell.area;
      const double v_wall = double(e.bodies[0].velocity[2]);
      const bool settled =
          std::abs(v_wall) < 0.05 * prm["compression_speed"] && std::abs(sb - sigma) < 0.1 * sigma;
      st.calm = settled ? st.calm + 1 : 0;
      if (st.calm >= 5) break;
      if (stop_requested()) return 128 + int(stop_signal);
      const auto now = std::chrono::steady_clock::now();
      if (std::chrono::duration<double>(now - last_print).count() > 5) {
        const auto planes = measure.wall_planes(e);
        fmt::print("compression: step {:>9} t {:.4f} s (at most {:.3g} s) h {:.2f} mm wall "
                   "speed {:.3g} m/s stress {:.4g} Pa (settles below {:.3g} m/s, within 10% of "
                   "{:g} Pa)\n",
                   e.step_count, e.time, st.t_compress_max, (planes.second - planes.first) * 1e3,
                   v_wall, sb, 0.05 * prm["compression_speed"], sigma);
        last_print = now;
      }
    }
    if (st.calm < 5) {
      // Out of time (20 times the time the wall needs to close the gap at compression_speed): the
      // packing never carried sigma at rest, so shearing it would measure a loose column.
      const auto planes = measure.wall_planes(e);
      throw std::runtime_error(fmt::format(
          "compression did not settle within {:.4g} s ({} steps): h {:.4g} mm, wall speed {:.3g} "
          "m/s (settled: below {:.3g} m/s), wall stress {:.4g} Pa (settled: within 10% of "
          "normal_stress = {:g} Pa); try a smaller wall_mass, another compression_speed or a "
          "smaller dt",
          st.t_compress_max, e.step_count, (planes.second - planes.first) * 1e3,
          double(e.bodies[0].velocity[2]), 0.05 * prm["compression_speed"],
          -double(e.bodies[0].force[2]) / cell.area + 0.0, sigma)); // + 0: no "-0 Pa"
    }
    fmt::print("shear_cell: compressed to sigma = {:g} Pa in {:.4g} s ({} steps)\n", sigma, e.time,
               e.step_count);
    set_viscosity(prm["viscosity"], false);
    e.bodies[1].velocity[0] = T(u_h);
    st.phase = "new shear";
  }
  if (st.phase == "new shear") {
    st.phase = "shear";
    st.t0 = e.time;
    const auto h0 = measure.wall_planes(e);
    st.h_start = h0.second - h0.first;
    snapshot();
    std::ofstream(dir / "timeseries.csv") << sample_header << "\n";
    write_checkpoint(dir, prm, e, st);
  } else {
    std::ofstream ts(dir / "timeseries.csv"); // what was measured up to the checkpoint
    ts << sample_header << "\n";
    for (const auto& smp : st.samples)
      write_sample(ts, smp);
  }

  // Shear (with u_h = 0 the cell is held for the time a wall at compression_speed takes).
  const double t0 = st.t0, h_start = st.h_start;
  const double u_ref = u_h > 0 ? u_h : prm["compression_speed"];
  const auto steps_for = [&](double strain) {
    return std::max<std::int64_t>(1, std::int64_t(strain * h_start / u_ref / double(e.dt)));
  };
  const auto steps_total =
      std::int64_t(std::ceil(prm["shear_strain"] * h_start / u_ref / double(e.dt)));
  const auto sample_every = steps_for(prm["sample_strain"]),
             snap_every = steps_for(prm["snapshot_strain"]);
  const auto checkpoint_every = steps_for(prm["checkpoint_strain"]);
  auto& samples = st.samples;
  double free_mass = 0;
  for (std::size_t k = 0; k < e.particles.size(); ++k)
    if (e.particles.body[k] == free_body) free_mass += double(e.particles.mass[k]);
  const double kinetic_scale =
      0.5 * free_mass * std::pow(std::max(u_h, prm["compression_speed"]), 2);
  std::ofstream ts(dir / "timeseries.csv", std::ios::app);
  auto last_print = std::chrono::steady_clock::now();
  const auto shear_wall_start = last_print;
  const std::int64_t first_step = st.shear_step + 1;
  // The top wall reaches u_h linearly over wall_speed_ramp strain units (0: at once), so a fast
  // wall does not hit the packing at full speed on its first step.
  const double t_ramp = prm["wall_speed_ramp"] * h_start / u_ref;
  for (std::int64_t s = first_step; s <= steps_total; ++s) {
    if (t_ramp > 0) e.bodies[1].velocity[0] = T(u_h * std::min(1.0, (e.time - t0) / t_ramp));
    // Only the steps that are measured need the force of each channel (contact and viscous).
    e.keep_channel_forces(s % sample_every == 0 || s % snap_every == 0 || s == steps_total);
    e.step();
    st.shear_step = s;
    if (s % sample_every == 0) {
      const auto smp = measure(e, u_ref * (e.time - t0) / h_start);
      watchdog(e, prm, smp.kinetic, kinetic_scale);
      samples.push_back(smp);
      st.profiles.insert(st.profiles.end(), measure.profile.begin(), measure.profile.end());
      write_sample(ts, smp);
    }
    if (s % snap_every == 0) snapshot();
    if (s % checkpoint_every == 0) ts.flush(), write_checkpoint(dir, prm, e, st);
    if (stop_requested()) return 128 + int(stop_signal);
    const auto now = std::chrono::steady_clock::now();
    if (std::chrono::duration<double>(now - last_print).count() > 5 || s == steps_total) {
      const double el =
          std::max(1e-9, std::chrono::duration<double>(now - shear_wall_start).count());
      const double rate = double(s - first_step + 1) / el;
      const auto& l = samples.empty() ? Sample{} : samples.back();
      const std::string solve =
          e.damping_scheme == DampingScheme::backward_euler
              ? fmt::format(" (implicit lubrication: {} iterations)", e.implicit.iterations)
              : "";
      fmt::print("step {:>9} t {:.4f} s strain {:.3f} h {:.2f} mm mu_eff {:.3f} {:.0f} steps/s ETA "
                 "{:.0f} s{}\n",
                 e.step_count, e.time, u_ref * (e.time - t0) / h_start, l.h * 1e3, l.mu_eff, rate,
                 double(steps_total - s) / rate, solve);
      std::fflush(stdout);
      last_print = now;
    }
  }
  ts.close();
  // The end state, for `--from` (a new run from here) and for a `--restart` that adds nothing.
  write_checkpoint(dir, prm, e, st);
  auto& snapshots = st.snapshots;

  // Steady state: h and mu_eff stationary (halves agree within 3 standard errors) from `start` on.
  std::vector<std::vector<double>> cols(18);
  for (const auto& smp : samples) {
    const double* v = &smp.t;
    for (std::size_t c = 0; c < 18; ++c)
      cols[c].push_back(v[c]);
  }
  // The start-up transient (the first transient_strain) is never averaged.
  const auto earliest = std::size_t(
      std::lower_bound(cols[1].begin(), cols[1].end(), prm["transient_strain"]) - cols[1].begin());
  // Kinetic energy joins h and mu_eff: a velocity profile still developing shows in it first.
  const long start = stats::steady_start({&cols[2], &cols[8], &cols[17]}, earliest);
  const bool steady = start >= 0;
  const std::size_t from = steady ? std::size_t(start) : std::max(earliest, samples.size() / 2);
  auto est = [&](std::size_t c) { return stats::block_average(cols[c], from); };
  const auto h = est(2), mu = est(8), phi = est(3);
  json summary;
  auto put = [&](const std::string& key, stats::Estimate v, const std::string& unit) {
    summary[key] = {{"mean", v.mean}, {"stderr", v.stderr_}, {"unit", unit}};
  };
  auto scaled = [](stats::Estimate v, double f) {
    return stats::Estimate{v.mean * f, v.stderr_ * std::abs(f)};
  };
  // Derived numbers use the nominal gamma_dot = u_h / h (the paper's definition).
  std::vector<double> gamma_series, ic, iv, is;
  const double eta = model_name == "lubricated" ? prm["viscosity"] : 0.0;
  for (double hh : cols[2]) {
    const double g = u_h / hh;
    gamma_series.push_back(g);
    ic.push_back(g * d_mean / std::sqrt(sigma / rho));
    iv.push_back(eta * g / sigma);
    is.push_back(iv.back() + prm["alpha"] * ic.back() * ic.back());
  }
  put("mu_eff", mu, "1");
  put("phi", phi, "1");
  put("h", h, "m");
  put("gamma_dot", stats::block_average(gamma_series, from), "1/s");
  put("I_c", stats::block_average(ic, from), "1");
  put("I_v", stats::block_average(iv, from), "1");
  put("I_s", stats::block_average(is, from), "1");
  std::vector<double> tau, sig;
  for (const auto& smp : samples)
    tau.push_back((smp.tau_top + smp.tau_bottom) / 2),
        sig.push_back((smp.sigma_top + smp.sigma_bottom) / 2);
  put("tau", stats::block_average(tau, from), "Pa");
  put("sigma", stats::block_average(sig, from), "Pa");
  put("tau_top", est(6), "Pa");
  put("tau_bottom", est(7), "Pa");
  put("tau_c", est(9), "Pa");
  put("tau_v", est(10), "Pa");
  put("Z_c", est(11), "1");
  put("phi_NR", est(12), "1");
  put("F", est(13), "1");
  put("T_g", est(14), "1 (T_g / (rho_p gamma_dot^2 <d>^2))");
  put("gamma_dot_bulk", est(15), "1/s");
  put("profile_r2", est(16), "1");
  (void)scaled;
  summary["steady"] = steady;
  // No sample after the transient (a run of fewer strain units than sample_strain past it): no
  // averaging window, and every mean above is null.
  summary["steady_from_strain"] = from < samples.size() ? json(cols[1][from]) : json(nullptr);
  summary["samples_averaged"] = samples.size() - from;
  summary["steps"] = e.step_count; // the engine's: compression and, after --from, the source's
  summary["shear_steps"] = st.shear_step; // this shear run's (restarts included)
  summary["list_rebuilds"] = st.rebuilds_before + e.neighbors.rebuild_count(); // restarts included
  summary["list_prunes"] = st.prunes_before + e.neighbors.prune_count();
  summary["dt"] = double(e.dt);
  // The far field the run used (far_field_every = 0 picks K at start-up; 1: none): the innermost
  // held shell's hold and gap (beyond far_field_gap unless that shell joined the every-step
  // list), and every shell's.
  summary["far_field_every"] = e.far_field.empty() ? 1 : e.far_field[0].every;
  summary["far_field_gap"] = e.far_field.empty() ? 0.0 : double(e.far_field[0].gap);
  summary["far_field"] = nlohmann::json::array();
  for (const auto& shell : e.far_field)
    summary["far_field"].push_back({{"gap_m", double(shell.gap)}, {"every", shell.every}});
  summary["wall_time_s"] = st.wall_s(); // all processes of the run, restarts included
  summary["parameters"] = prm.to_json();
  summary["parameters"]["length_x"] = cell.lx;

  // The final state: its snapshot, its own measurements (checkable against that snapshot), the
  // velocity profile (u_x / u_h in bins of (z - z_b)/h) and the force-network slice.
  if (snapshots.back().first != e.time) snapshot();
  const auto fin = measure(e, 0);
  summary["final"] = {{"time", e.time},
                      {"h", fin.h},
                      {"phi", fin.phi},
                      {"Z_c", fin.z_c},
                      {"phi_NR", fin.phi_nr},
                      {"T_g", fin.t_g},
                      {"snapshot", snapshots.back().second}};
  {
    // The velocity profile averaged over the samples of the averaging window (u_x summed per bin
    // over them, over the count); with no window (no sample past the transient, or samples from a
    // checkpoint of a build that kept no profiles) the final state's.
    const auto bins = std::size_t(measure.bins);
    const bool windowed = from < samples.size() && st.profiles.size() == 2 * bins * samples.size();
    std::vector<double> profile(2 * bins, 0.0);
    if (windowed) {
      for (std::size_t i = from; i < samples.size(); ++i)
        for (std::size_t k = 0; k < 2 * bins; ++k)
          profile[k] += st.profiles[2 * bins * i + k];
    } else {
      profile = measure.profile;
    }
    const std::size_t profile_samples = windowed ? samples.size() - from : 0;
    summary["profile_samples"] = profile_samples;
    std::ofstream prof(dir / "profile.csv");
    prof << "z_over_h,u_x_over_u_h,count\n"; // count: particles in the bin, mean over the samples
    for (std::size_t k = 0; k < bins; ++k) {
      const double count = profile[bins + k];
      prof << fmt::format("{:.4f},{:.6g},{:.6g}\n", (k + 0.5) / double(bins),
                          count > 0 ? profile[k] / count / std::max(u_h, 1e-300) : 0.0,
                          count / double(std::max<std::size_t>(profile_samples, 1)));
    }
  }
  // Closed (flushed) before the summary: a summary.json that exists is a finished run, and the
  // plots read these files.
  {
    std::ofstream net(dir / "force_network.csv");
    net << "x_a,z_a,x_b,z_b,f,strong\n";
    std::vector<InteractionRecord<T>> slice;
    double f_sum = 0;
    std::size_t f_n = 0;
    const double y_mid = cell.ly / 2;
    for_each_interaction(e, [&](const auto& r) {
      if (r.plane || r.channel != 0 || r.overlap <= 0) return;
      const double f = std::sqrt(double(norm2(r.force)));
      f_sum += f, ++f_n;
      const double ya = e.particles.y[r.a];
      if (std::abs(ya - y_mid) <= 1.5e-3) slice.push_back(r);
    });
    const double f_mean = f_n ? f_sum / double(f_n) : 0;
    for (const auto& r : slice) {
      const double f = std::sqrt(double(norm2(r.force)));
      const auto& p = e.particles;
      const double xb = p.x[r.a] - r.n.x * (p.radius[r.a] + p.radius[r.b] - r.overlap);
      const double zb = p.z[r.a] - r.n.z * (p.radius[r.a] + p.radius[r.b] - r.overlap);
      net << fmt::format("{:.6g},{:.6g},{:.6g},{:.6g},{:.6g},{}\n", double(p.x[r.a]),
                         double(p.z[r.a]), xb, zb, f, f >= f_mean ? 1 : 0);
    }
    summary["force_network"] = {{"mean_contact_force_N", f_mean},
                                {"slice_y_m", {y_mid - 1.5e-3, y_mid + 1.5e-3}}};
  }
  // Written last and atomically: a summary.json that exists is a finished run (the sweep relies
  // on this to skip finished cases).
  std::ofstream(dir / "summary.json.tmp") << summary.dump(2) << "\n";
  fs::rename(dir / "summary.json.tmp", dir / "summary.json");
  fmt::print("shear_cell: steady = {}, mu_eff = {:.4f} +- {:.4f}, phi = {:.4f} +- {:.4f}, I_c = "
             "{:.4g}; {} steps "
             "in {:.1f} s; results in {}\n",
             steady, mu.mean, mu.stderr_, phi.mean, phi.stderr_,
             summary["I_c"]["mean"].get<double>(), e.step_count,
             summary["wall_time_s"].get<double>(), dir.string());
  if (prm.flag("plots")) {
    const std::string cmd =
        fmt::format("/usr/bin/python3 '{}/tools/plot_shear.py' '{}'", DEM_SOURCE_DIR, dir.string());
    if (std::system(cmd.c_str()) != 0)
      fmt::print(stderr, "shear_cell: warning: plotting failed ({})\n", cmd);
  }
  return 0;
}

template <class T>
int dispatch(const Params& prm, const fs::path& dir, const Launch& how) {
  const Material mat{"grain",
                     prm["youngs_modulus"],
                     prm["poisson_ratio"],
                     prm["density"],
                     prm["restitution"],
                     prm["friction"],
                     prm.flag("attractive_damping")};
  HertzMindlin<T> contact({mat}, {});
  const double d_mean = (prm["diameter_min"] + prm["diameter_max"]) / 2;
  // What a scene does not need is compiled out: eta = 0 is the dry model (a contact-range pair
  // list, no lubrication kernel); mu_p = 0 dry takes the model without history or rotation.
  const bool dry = prm.text.at("model") == "dry" || prm["viscosity"] == 0;
  const std::string name = prm.text.at("model") == "dry" ? "dry" : "lubricated at eta = 0: dry";
  if (dry && prm["friction"] == 0)
    return run<T>(prm, DryFrictionless<T>(HertzMindlin<T, false>({mat}, {})), dir,
                  name + ", frictionless", how);
  if (dry) return run<T>(prm, Dry<T>(contact), dir, name, how);
  const auto lub = lubrication_of<T>(prm, d_mean, prm["viscosity"]);
  lub.validate();
  return run<T>(prm, Lubricated<T>(contact, lub), dir, "lubricated", how);
}

} // namespace

int main(int argc, char** argv) {
  CLI::App app{"shear_cell: plane shear of a granular layer between rough walls under constant "
               "normal stress"};
  std::string case_file, out;
  std::vector<std::string> sets;
  bool list_keys = false, check_only = false;
  app.add_option("case", case_file, "case file (TOML, flat key = value); defaults when omitted");
  app.add_option("--out", out, "output directory");
  app.add_option("--set", sets, "override one key: --set key=value (repeatable)");
  std::string restart_dir, from_dir;
  app.add_option("--restart", restart_dir, "continue the run in DIR from its checkpoint");
  app.add_option("--from", from_dir,
                 "new shear run in --out from the sheared state of DIR's checkpoint; --set may "
                 "change the run keys (dt, lubrication_integrator, strains, ...)");
  app.add_flag("--keys", list_keys, "list every key with unit, default and allowed range");
  app.add_flag("--check", check_only, "validate the case and exit (0: valid, 2: not)");
  CLI11_PARSE(app, argc, argv);
  // Line-buffered progress, so a log file or a pipe (tee, a job scheduler) sees each line at once.
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  if (list_keys) {
    for (const auto& k : numeric_keys)
      fmt::print("{:<22} {:<8} default {:<10g} {}; allowed: {}\n", k.name, k.unit, k.fallback,
                 k.doc, range_text(k));
    for (const auto& [k, v] : text_keys)
      fmt::print("{:<22} {:<8} default {:<10} one of {}\n", k, "", text_defaults.at(k),
                 fmt::join(v, ", "));
    return 0;
  }
  try {
    std::optional<io::CheckpointReader> checkpoint;
    Params prm;
    auto load_checkpoint_of = [&](const std::string& dir) {
      checkpoint.emplace(fs::path(dir) / "checkpoint.bin");
      prm = default_params(); // a key newer than the checkpoint keeps its default
      const auto& saved = checkpoint->header()["parameters"];
      for (const auto& [k, v] : saved.items())
        set_value(prm, k,
                  v.is_string() ? v.get<std::string>() : fmt::format("{:.17g}", v.get<double>()),
                  "checkpoint");
    };
    if (!restart_dir.empty() && !from_dir.empty())
      throw InputError("--restart and --from exclude each other");
    if (!restart_dir.empty()) {
      if (!case_file.empty() || !sets.empty() || !out.empty())
        throw InputError("--restart DIR takes no case file, no --set and no --out (the run "
                         "continues in DIR)");
      out = restart_dir;
      load_checkpoint_of(restart_dir);
    } else if (!from_dir.empty()) {
      if (!case_file.empty()) throw InputError("--from takes no case file (only --set)");
      if (out.empty()) throw InputError("--out DIR is required");
      if (fs::weakly_canonical(out) == fs::weakly_canonical(from_dir))
        throw InputError(fmt::format("--from {}: --out must be another directory", from_dir));
      load_checkpoint_of(from_dir);
      // The scene stays what it is; what may change is how it is run and measured.
      static const std::vector<std::string> run_keys = {"dt",
                                                        "dt_fraction",
                                                        "force_dt",
                                                        "lubrication_integrator",
                                                        "shear_strain",
                                                        "transient_strain",
                                                        "sample_strain",
                                                        "snapshot_strain",
                                                        "checkpoint_strain",
                                                        "plots",
                                                        "implicit_tolerance",
                                                        "max_overlap",
                                                        "prune_margin_of_skin",
                                                        "far_field_every",
                                                        "far_field_gap",
                                                        "far_field_shells"};
      for (const auto& s : sets) {
        const auto eq = s.find('=');
        const std::string key = s.substr(0, eq);
        if (eq == std::string::npos ||
            std::find(run_keys.begin(), run_keys.end(), key) == run_keys.end())
          throw InputError(fmt::format("--from: --set {}: allowed: one of {} = value", s,
                                       fmt::join(run_keys, ", ")));
        set_value(prm, key, s.substr(eq + 1), "--set");
      }
      set_value(prm, "wall_speed_ramp", "0", "--from"); // the wall is already at speed
      check_strains(prm);
    } else {
      prm = read_params(case_file, sets);
      if (out.empty() && !check_only) throw InputError("--out DIR is required");
    }
    const Launch how{checkpoint ? &*checkpoint : nullptr, !from_dir.empty(), check_only};
    const int code = prm.text.at("precision") == "float" ? dispatch<float>(prm, out, how)
                                                         : dispatch<double>(prm, out, how);
    if (check_only)
      fmt::print("shear_cell: {} is valid\n", case_file.empty() ? "the default case" : case_file);
    return code;
  } catch (const InputError& e) {
    fmt::print(stderr, "shear_cell: error: {}\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    fmt::print(stderr, "shear_cell: stopped: {}\n", e.what());
    return 3;
  }
}
