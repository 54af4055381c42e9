// Scene: a free cluster of 512 frictional, lubricated spheres on a jittered cubic lattice (no
// walls, no gravity, a closed box far larger than the cluster), converging with random spins so
// that contacts and lubricated gaps form. Claim (Newton's third law and the lever arms R_i + gap/2,
// R_j + gap/2 that add to |r_ij|): total momentum and total angular momentum (orbital + spin) are
// conserved to round-off; velocity Verlet keeps both exactly, so the bound is eps times the number
// of steps times the scale of the summed terms. With the far field held (Engine::far_field: one
// shell, 4 steps beyond a gap of 0.25 mm; or three shells, 2, 4 and 8 steps beyond 0, 0.25 and
// 0.5 mm) the held forces are still equal and opposite: momentum to round-off as before. Angular
// momentum is not exact there: a held force acts along the line of centres of its evaluation, not
// of the present positions, so its pair's orbital and spin torques cancel only to within |F| times
// how far the pair turned over the hold (not checked).
#include "models/compose.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>

using namespace dem;

TEST_CASE_TEMPLATE("momentum and angular momentum are conserved by frictional lubricated contacts",
                   T, float, double) {
  Material m{"glass", 1e7, 0.3, 2650, 0.5, 0.5};
  PitoisLubrication<T> lub{.viscosity = T(0.05), .gap_min = T(1.25e-4), .gap_max = T(1.25e-3)};
  Engine<T, Lubricated<T>> e(Lubricated<T>(HertzMindlin<T>({m}, {}), lub));
  e.box.lower = {T(-0.05), T(-0.05), T(-0.05)};
  e.box.upper = {T(0.05), T(0.05), T(0.05)};
  e.box.periodic = {false, false, false};
  std::mt19937_64 rng(8);
  std::normal_distribution<double> g(0, 0.02);
  auto& p = e.particles;
  std::uniform_real_distribution<double> u(-1, 1), diameter(1e-3, 1.5e-3);
  const double spacing = 1.55e-3;
  for (int a = 0; a < 8; ++a)
    for (int b = 0; b < 8; ++b)
      for (int c = 0; c < 8; ++c)
        p.add(T((a - 3.5) * spacing + 2e-5 * u(rng)), T((b - 3.5) * spacing + 2e-5 * u(rng)),
              T((c - 3.5) * spacing + 2e-5 * u(rng)), T(diameter(rng) / 2), T(2650));
  for (std::size_t k = 0; k < p.size(); ++k) {
    p.vx[k] = T(-40 * p.x[k] + g(rng)), p.vy[k] = T(-40 * p.y[k] + g(rng)),
    p.vz[k] = T(-40 * p.z[k] + g(rng));
    p.wx[k] = T(50 * g(rng)), p.wy[k] = T(50 * g(rng)), p.wz[k] = T(50 * g(rng));
  }
  e.dt = T(2e-6);
  SUBCASE("every pair at every step") {}
  SUBCASE("the far field held for 4 steps") { e.far_field = {{T(2.5e-4), 4}}; }
  SUBCASE("the far field in three shells, held for 2, 4 and 8 steps") {
    e.far_field = {{T(0), 2}, {T(2.5e-4), 4}, {T(5e-4), 8}};
  }
  e.setup();
  REQUIRE(e.neighbors.far_pairs.size() == e.far_field.size());
  for (const auto& far : e.neighbors.far_pairs) // each shell holds hundreds of pairs or more
    REQUIRE(far.size() > 500);
  auto totals = [&] {
    std::array<double, 6> s{}, scale{};
    for (std::size_t k = 0; k < p.size(); ++k) {
      const double m_ = p.mass[k], I = 1 / double(p.inv_inertia[k]);
      const double v[3] = {p.vx[k], p.vy[k], p.vz[k]}, r[3] = {p.x[k], p.y[k], p.z[k]};
      const double w[3] = {p.wx[k], p.wy[k], p.wz[k]};
      for (int a = 0; a < 3; ++a)
        s[a] += m_ * v[a], scale[a] += std::abs(m_ * v[a]);
      const double L[3] = {m_ * (r[1] * v[2] - r[2] * v[1]) + I * w[0],
                           m_ * (r[2] * v[0] - r[0] * v[2]) + I * w[1],
                           m_ * (r[0] * v[1] - r[1] * v[0]) + I * w[2]};
      for (int a = 0; a < 3; ++a)
        s[3 + a] += L[a], scale[3 + a] += std::abs(L[a]);
    }
    return std::pair{s, scale};
  };
  const auto [before, scale] = totals();
  const int steps = 2000;
  e.run(steps);
  const auto [after, scale_after] = totals();
  std::size_t contacts = 0;
  for (std::size_t q = 0; q < e.pair_forces.size(); ++q)
    contacts += e.pair_forces.force(0, q).x != 0;
  CHECK(contacts > 100);
  const double eps = std::numeric_limits<T>::epsilon();
  for (int a = 0; a < (e.far_field.empty() ? 6 : 3); ++a) {
    // Each step rounds every velocity twice and every position once: the drift of a sum of N
    // terms is bounded by ~ 4 eps * steps * (sum of magnitudes), far above the typical sqrt(steps).
    const double bound = 4 * eps * steps * std::max(scale[a], scale_after[a]);
    INFO("component " << a << ": before " << before[a] << ", after " << after[a]);
    CHECK(std::abs(after[a] - before[a]) <= bound);
  }
}
