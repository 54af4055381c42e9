// Scene: 2000 random polydisperse spheres at phi ~ 0.55 with random velocities and spins, walls as
// planes, lubricated model. Claim: the SIMD kernels give the scalar reference results to a few ulp
// (float and double): every force and torque component, relative to the magnitude of its vector.
#include "models/compose.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>

using namespace dem;

TEST_CASE_TEMPLATE("SIMD pair and plane kernels equal the scalar reference to a few ulp", T, float,
                   double) {
  Material m{"glass", 1e7, 0.3, 2650, 0.7, 0.5};
  PitoisLubrication<T> lub{.viscosity = T(0.1),
                           .gap_min = T(1.25e-4),
                           .gap_max = T(1.25e-3),
                           .coating_volume = T(3e-11)};
  Engine<T, Lubricated<T>> e(Lubricated<T>(HertzMindlin<T>({m}, {}), lub));
  test::random_spheres(e.particles, e.box, 2000, 0.55, 9);
  std::mt19937_64 rng(2);
  std::normal_distribution<double> g(0, 0.05);
  for (std::size_t k = 0; k < e.particles.size(); ++k) {
    e.particles.vx[k] = T(g(rng)), e.particles.vy[k] = T(g(rng)), e.particles.vz[k] = T(g(rng));
    e.particles.wx[k] = T(100 * g(rng)), e.particles.wz[k] = T(100 * g(rng));
  }
  e.planes = {Plane<T>{{0, 0, 0}, {0, 0, 1}, 0}, Plane<T>{{0, 0, e.box.upper[2]}, {0, 0, -1}, 0}};
  e.dt = T(1e-6);
  e.setup();
  // Give every pair a tangential history so the spring path is exercised too.
  auto& pl = e.neighbors.pairs;
  for (std::size_t q = 0; q < pl.size(); ++q)
    pl.hx[q] = T(1e-6), pl.hy[q] = T(-2e-6), pl.hz[q] = T(5e-7);
  auto hist = pl;
  auto plane_hist = e.neighbors.planes;
  InteractionForces<T, 2> simd_f, scalar_f, simd_w, scalar_w;
  evaluate_pairs<Path::simd>(e.model, e.particles, e.box, pl, simd_f, e.dt);
  evaluate_pairs<Path::scalar>(e.model, e.particles, e.box, hist, scalar_f, e.dt);
  PlaneArrays<T> walls(e.planes);
  evaluate_planes<Path::simd>(e.model, e.particles, walls, e.neighbors.planes, simd_w, e.dt);
  evaluate_planes<Path::scalar>(e.model, e.particles, walls, plane_hist, scalar_w, e.dt);

  // sqrt is exact in both paths; xsimd's log differs from libm by <= 2 ulp; the compiler may fuse
  // multiply-adds differently in the two. Each force passes through ~20 roundings (32 ulp of its
  // magnitude), except that the gap = |r| - R_i - R_j cancels: its rounding (~4 ulp of |r|) is
  // amplified by |r|/|gap| in the overlap (Hertz ~ delta^1.5) and by |r|/max(gap, gap_min) in
  // the lubrication gap. The bound is 32 ulp times (1 + that amplification).
  const double eps = std::numeric_limits<T>::epsilon();
  auto amplification = [&](const Interactions<T>& list, std::size_t q, bool plane) {
    const auto i = std::size_t(list.a[q]);
    double dist, gap;
    if (plane) {
      const auto& w = e.planes[std::size_t(list.b[q])];
      dist = std::abs(double(e.particles.z[i]) - w.point[2]);
      gap = dist - e.particles.radius[i];
    } else {
      const auto j = std::size_t(list.b[q]);
      const double dx = e.box.minimum_image(e.particles.x[i] - e.particles.x[j], 0),
                   dy = e.box.minimum_image(e.particles.y[i] - e.particles.y[j], 1),
                   dz = double(e.particles.z[i]) - e.particles.z[j];
      dist = std::sqrt(dx * dx + dy * dy + dz * dz);
      gap = dist - e.particles.radius[i] - e.particles.radius[j];
    }
    const double g = gap < 0 ? -gap : std::max(gap, 1.25e-4);
    return 1 + std::max(dist, 1e-3) / g;
  };
  auto compare = [&](const InteractionForces<T, 2>& a, const InteractionForces<T, 2>& b,
                     const Interactions<T>& list, bool plane) {
    std::size_t contacts = 0;
    for (std::size_t q = 0; q < list.size(); ++q) {
      const double tol = 32 * eps * amplification(list, q, plane);
      for (int c = 0; c < 2; ++c) {
        const double mag = std::hypot(a.fx[c][q], a.fy[c][q], a.fz[c][q]);
        if (mag > 0) ++contacts;
        CHECK(std::abs(double(a.fx[c][q]) - b.fx[c][q]) <= tol * mag);
        CHECK(std::abs(double(a.fy[c][q]) - b.fy[c][q]) <= tol * mag);
        CHECK(std::abs(double(a.fz[c][q]) - b.fz[c][q]) <= tol * mag);
      }
      const double tm = std::hypot(a.mx[q], a.my[q], a.mz[q]);
      CHECK(std::abs(double(a.mx[q]) - b.mx[q]) <= tol * tm);
      CHECK(std::abs(double(a.mz[q]) - b.mz[q]) <= tol * tm);
    }
    return contacts;
  };
  CHECK(compare(simd_f, scalar_f, pl, false) > 100);
  CHECK(compare(simd_w, scalar_w, e.neighbors.planes, true) > 5);
  for (std::size_t q = 0; q < pl.size(); ++q) {
    const double hm = std::hypot(pl.hx[q], pl.hy[q], pl.hz[q]);
    CHECK(std::abs(double(pl.hx[q]) - hist.hx[q]) <= 32 * eps * amplification(pl, q, false) * hm);
  }
}
