#pragma once
// The scene shared by the benchmarks: a dense random polydisperse packing of glass-like spheres
// (diameters uniform in [1, 1.5] mm, density 2650 kg/m^3, solid fraction 0.55) in a cubic box
// periodic in x and y with plane walls at z = 0 and z = H. Placement: uniformly random (overlaps
// allowed), then a geometric overlap removal (each sweep pushes every overlapping pair apart by
// 1.8 x half its overlap; walls hold z in [r, H - r]) until the largest overlap is below 0.1 % of
// the contact distance. Then random velocities (0.05 m/s per component) and spins, gravity, and a
// few hundred real steps of the engine (Hertz-Mindlin, E = 1e7 Pa, dt = 3.6e-6 s), so the lists,
// contacts and tangential histories are those of a dense agitated state rather than of a lattice
// or of an overlap-ridden random placement.
#include "core/engine.hpp"
#include "models/compose.hpp"
#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <memory>
#include <numbers>
#include <omp.h>
#include <random>
#include <stdexcept>
#include <type_traits>
#include <utility>
#include <vector>

namespace dem::bench {

inline constexpr double solid_fraction = 0.55;
inline constexpr double density = 2650;
inline constexpr double time_step = 3.6e-6;
inline constexpr double d_min = 1.0e-3, d_max = 1.5e-3;

inline Material glass() { return Material{"glass", 1e7, 0.3, 2650, 0.8, 0.5}; }

template <std::floating_point T>
Dry<T> make_model(std::type_identity<Dry<T>>) {
  return Dry<T>(HertzMindlin<T>({glass()}, {}));
}
// The same glass at mu_p = 0: what a frictionless scene saves (no history, no rotation).
template <std::floating_point T>
DryFrictionless<T> make_model(std::type_identity<DryFrictionless<T>>) {
  Material m = glass();
  m.friction = 0;
  return DryFrictionless<T>(HertzMindlin<T, false>({m}, {}));
}
template <std::floating_point T>
Lubricated<T> make_model(std::type_identity<Lubricated<T>>) {
  PitoisLubrication<T> lub{.viscosity = T(0.1), .gap_min = T(1.25e-4), .gap_max = T(1.25e-3)};
  lub.validate();
  return Lubricated<T>(HertzMindlin<T>({glass()}, {}), lub);
}

struct Packing {
  double L = 0, H = 0; // box: [0, L)^2 periodic, [0, H] bounded
  std::vector<double> x, y, z, r;
  double max_overlap = 0; // largest overlap / (r_i + r_j) left by the overlap removal
  int sweeps = 0;
};

// See the file comment. Deterministic for a seed (and for any thread count: each particle sums
// its own pushes). `push` > 1 over-relaxes the pushes (1.8: ~50 sweeps instead of ~400 at 1).
inline Packing random_packing(std::size_t n, unsigned seed, double phi = solid_fraction,
                              double tol = 1e-3, double push = 1.8, int max_sweeps = 2000) {
  Packing pk;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> dd(d_min, d_max), u(0, 1);
  pk.r.resize(n);
  double volume = 0;
  for (auto& r : pk.r)
    r = dd(rng) / 2, volume += 4.0 / 3.0 * std::numbers::pi * r * r * r;
  pk.L = pk.H = std::cbrt(volume / phi);
  const double L = pk.L, H = pk.H;
  pk.x.resize(n), pk.y.resize(n), pk.z.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    pk.x[k] = u(rng) * L, pk.y[k] = u(rng) * L;
    pk.z[k] = pk.r[k] + u(rng) * (H - 2 * pk.r[k]);
  }
  // Cells at least d_max wide: every overlapping pair is in adjacent cells; with >= 3 cells per
  // periodic axis the image of the neighbour cell is unique and its shift is known.
  const int nc = static_cast<int>(std::floor(L / d_max)),
            nz = std::max(1, static_cast<int>(std::floor(H / d_max)));
  if (nc < 3) throw std::invalid_argument("random_packing: box too small for the grid (n >= ~200)");
  const double inv_c = nc / L, inv_z = nz / H;
  std::vector<int> cell(n), start(std::size_t(nc * nc * nz) + 1), order(n);
  std::vector<double> sx(n), sy(n), sz(n), cx_(n), cy_(n), cz_(n), cr(n), px(n), py(n), pz(n);
  auto wrap = [L](double c) {
    c -= L * std::floor(c / L);
    return c >= L ? c - L : c;
  };
  for (int sweep = 0; sweep < max_sweeps; ++sweep) {
    std::fill(start.begin(), start.end(), 0);
    for (std::size_t k = 0; k < n; ++k) {
      const int cx = std::min(int(pk.x[k] * inv_c), nc - 1),
                cy = std::min(int(pk.y[k] * inv_c), nc - 1);
      const int cz = std::clamp(int(pk.z[k] * inv_z), 0, nz - 1);
      cell[k] = cx + nc * (cy + nc * cz);
      ++start[std::size_t(cell[k]) + 1];
    }
    for (std::size_t c = 1; c < start.size(); ++c)
      start[c] += start[c - 1];
    {
      std::vector<int> fill(start.begin(), start.end() - 1);
      for (std::size_t k = 0; k < n; ++k)
        order[std::size_t(fill[std::size_t(cell[k])]++)] = int(k);
    }
    // Cell-ordered copies, so the inner loop streams.
    for (std::size_t s = 0; s < n; ++s) {
      const auto k = std::size_t(order[s]);
      cx_[s] = pk.x[k], cy_[s] = pk.y[k], cz_[s] = pk.z[k], cr[s] = pk.r[k];
    }
    double worst = 0;
#pragma omp parallel for schedule(static) reduction(max : worst)
    for (std::size_t i = 0; i < n; ++i) {
      const int c = cell[std::size_t(order[i])], cx = c % nc, cy = (c / nc) % nc,
                cz = c / (nc * nc);
      double ax = 0, ay = 0, az = 0;
      for (int dz = -1; dz <= 1; ++dz) {
        const int kz = cz + dz;
        if (kz < 0 || kz >= nz) continue;
        for (int dy = -1; dy <= 1; ++dy) {
          const int ky = cy + dy;
          const double shift_y = ky < 0 ? -L : ky >= nc ? L : 0;
          for (int dx = -1; dx <= 1; ++dx) {
            const int kx = cx + dx;
            const double shift_x = kx < 0 ? -L : kx >= nc ? L : 0;
            const int c2 = (kx + nc) % nc + nc * ((ky + nc) % nc + nc * kz);
            for (int j = start[std::size_t(c2)]; j < start[std::size_t(c2) + 1]; ++j) {
              const double rx = cx_[i] - (cx_[std::size_t(j)] + shift_x);
              const double ry = cy_[i] - (cy_[std::size_t(j)] + shift_y);
              const double rz = cz_[i] - cz_[std::size_t(j)];
              const double contact = cr[i] + cr[std::size_t(j)], d2 = rx * rx + ry * ry + rz * rz;
              if (d2 >= contact * contact || std::size_t(j) == i) continue;
              const double d = std::sqrt(d2), ov = contact - d;
              worst = std::max(worst, ov / contact);
              const double s = d > 0 ? 0.5 * push * ov / d : 0.0;
              ax += s * rx, ay += s * ry, az += s * rz;
            }
          }
        }
      }
      px[i] = ax, py[i] = ay, pz[i] = az;
    }
    pk.max_overlap = worst;
    pk.sweeps = sweep;
    if (worst < tol) break;
    for (std::size_t s = 0; s < n; ++s) {
      const auto k = std::size_t(order[s]);
      pk.x[k] = wrap(pk.x[k] + px[s]), pk.y[k] = wrap(pk.y[k] + py[s]);
      pk.z[k] = std::clamp(pk.z[k] + pz[s], pk.r[k], H - pk.r[k]);
    }
  }
  if (pk.max_overlap >= tol)
    throw std::runtime_error("random_packing: overlap removal did not converge");
  return pk;
}

// One packing per n, shared by every (real, model) scene.
inline const Packing& packing(std::size_t n, unsigned seed) {
  static std::map<std::pair<std::size_t, unsigned>, Packing> cache;
  auto it = cache.find({n, seed});
  if (it == cache.end()) it = cache.emplace(std::pair{n, seed}, random_packing(n, seed)).first;
  return it->second;
}

// An engine on the packing above, set up (after `configure`, if given) and stepped
// `relax_steps` times.
template <std::floating_point T, class M>
std::unique_ptr<Engine<T, M>>
build_engine(std::size_t n, int relax_steps, unsigned seed = 7,
             const std::function<void(Engine<T, M>&)>& configure = {}) {
  const Packing& pk = packing(n, seed);
  auto e = std::make_unique<Engine<T, M>>(make_model<T>(std::type_identity<M>{}));
  e->box.lower = {T(0), T(0), T(0)};
  e->box.upper = {T(pk.L), T(pk.L), T(pk.H)};
  e->box.periodic = {true, true, false};
  std::mt19937_64 rng(seed + 1);
  std::normal_distribution<double> g(0, 0.05);
  auto& p = e->particles;
  for (std::size_t k = 0; k < n; ++k) {
    p.add(T(pk.x[k]), T(pk.y[k]), T(pk.z[k]), T(pk.r[k]), T(density));
    p.vx[k] = T(g(rng)), p.vy[k] = T(g(rng)), p.vz[k] = T(g(rng));
    // Spins with surface speeds ~ the translational ones.
    p.wx[k] = T(g(rng) / pk.r[k]), p.wy[k] = T(g(rng) / pk.r[k]), p.wz[k] = T(g(rng) / pk.r[k]);
  }
  e->planes = {Plane<T>{{T(0), T(0), T(0)}, {T(0), T(0), T(1)}, 0},
               Plane<T>{{T(0), T(0), T(pk.H)}, {T(0), T(0), T(-1)}, 0}};
  e->gravity = {T(0), T(0), T(-9.81)};
  e->dt = T(time_step);
  if (configure) configure(*e);
  e->setup();
  e->run(relax_steps);
  double vmax = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const double v = std::hypot(double(p.vx[k]), double(p.vy[k]), double(p.vz[k]));
    if (!std::isfinite(v) || !std::isfinite(double(p.z[k])))
      throw std::runtime_error("scene blew up");
    vmax = std::max(vmax, v);
  }
  if (vmax > 1.0) throw std::runtime_error("scene blew up: a speed above 1 m/s after relaxation");
  return e;
}

// Relaxed scenes are built once per (T, model, n) and copied by each benchmark run. The same 400
// steps at every N, so that the scan against N compares one state of the packing: relaxed 20 steps
// (until session 23), the 1e6 scene stepped at 89.3 ms against 83.0 relaxed 400 (scan/dry, 48
// steps, each window with one list upkeep; BENCHMARKS.md session 23). At 1e6 the relaxation takes
// a while: ~20 s dry on 2 threads, ~2 min for the lubricated memory scene.
inline constexpr int relaxation_steps = 400;

template <std::floating_point T, class M>
std::map<std::size_t, std::unique_ptr<Engine<T, M>>>& relaxed_cache() {
  static std::map<std::size_t, std::unique_ptr<Engine<T, M>>> cache;
  return cache;
}

// build_engine on all cores (results do not depend on it; setup is faster).
template <std::floating_point T, class M>
std::unique_ptr<Engine<T, M>>
build_relaxed(std::size_t n, const std::function<void(Engine<T, M>&)>& configure = {}) {
  const int before = omp_get_max_threads();
  omp_set_num_threads(omp_get_num_procs());
  auto e = build_engine<T, M>(n, relaxation_steps, 7, configure);
  omp_set_num_threads(before);
  return e;
}

template <std::floating_point T, class M>
const Engine<T, M>& relaxed(std::size_t n) {
  auto& slot = relaxed_cache<T, M>()[n];
  if (!slot) slot = build_relaxed<T, M>(n);
  return *slot;
}

// From this N on, a run's peak RSS is the memory per particle of README "Benchmarks": it holds
// one engine (relaxed_for_run) and rebuilds its lists (bench_step).
inline constexpr std::size_t memory_scene_n = 1000000;

// The relaxed scene for a run that steps it: a copy of the cached one, or for a memory scene the
// cached one itself, taken out of the cache (with a copy the process would hold two engines, and
// its peak RSS twice the lists); a later run builds it again.
template <std::floating_point T, class M>
std::unique_ptr<Engine<T, M>> relaxed_for_run(std::size_t n) {
  relaxed<T, M>(n);
  auto& slot = relaxed_cache<T, M>()[n];
  if (n >= memory_scene_n) return std::move(slot);
  return std::make_unique<Engine<T, M>>(*slot);
}

// Geometry of a listed pair: surface gap (m), from the current positions.
template <std::floating_point T>
double pair_gap(const Particles<T>& p, const Box<T>& box, std::size_t i, std::size_t j) {
  const double dx = box.minimum_image(p.x[i] - p.x[j], 0),
               dy = box.minimum_image(p.y[i] - p.y[j], 1),
               dz = box.minimum_image(p.z[i] - p.z[j], 2);
  return std::sqrt(dx * dx + dy * dy + dz * dz) - double(p.radius[i]) - double(p.radius[j]);
}

} // namespace dem::bench
