// Pitois lubrication (paper Eq. 4) against the formula and against the analytic approach.
#include "collisions.hpp"
#include "relative.hpp"
#include <doctest/doctest.h>
#include <random>

using namespace dem;

namespace {
// The force of Eq. 4 written out independently of the kernel.
struct Eq4 {
  double eta, gap_min, gap_max, volume;
  double gf(double r, double delta) const {
    return std::isinf(volume) ? 1.0 : 1 - 1 / std::sqrt(1 + volume / (M_PI * r * delta * delta));
  }
  double normal(double r, double gap, double vn) const {
    if (gap >= gap_max) return 0;
    const double d = std::max(gap, gap_min);
    return -6 * M_PI * eta * r * r * gf(r, d) * gf(r, d) * vn / d;
  }
  double tangential_coefficient(double r, double gap) const {
    if (gap >= gap_max) return 0;
    const double d = std::max(gap, gap_min);
    return 6 * M_PI * eta * r * (8.0 / 15.0 * std::log(r / d) + 0.9588);
  }
};
} // namespace

TEST_CASE_TEMPLATE("lubrication force equals Eq. 4 at given gaps and velocities", T, float,
                   double) {
  for (double volume : {std::numeric_limits<double>::infinity(), 2e-11}) {
    PitoisLubrication<T> lub{.viscosity = T(0.5),
                             .gap_min = T(1.25e-4),
                             .gap_max = T(1.25e-3),
                             .coating_volume = T(volume),
                             .tangential = T(1)};
    const Eq4 ref{0.5, 1.25e-4, 1.25e-3, volume};
    std::mt19937_64 rng(1);
    std::uniform_real_distribution<double> gap(-5e-5, 1.5e-3), v(-0.1, 0.1), r(2.5e-4, 3.75e-4);
    for (int k = 0; k < 200; ++k) {
      PairKinematics<T> kin;
      kin.n = {T(0), T(0), T(1)};
      kin.gap = T(gap(rng));
      kin.r_eff = T(r(rng));
      kin.m_eff = T(1e-6);
      kin.v_n = T(v(rng));
      kin.v_t = {T(v(rng)), T(v(rng)), T(0)};
      kin.type = 0;
      kin.dt = T(1e-6);
      Vec3<T> h = Vec3<T>::zero();
      ChannelForce<T> out[1];
      lub.evaluate(kin, h, out);
      // float: a few ulp of the operands (gap, radius) propagate through log and 1/delta.
      const double tol = std::is_same_v<T, float> ? 1e-5 : 1e-12;
      const double fn = ref.normal(kin.r_eff, kin.gap, kin.v_n);
      auto near = [&](double got, double want) {
        return std::abs(got - want) <= tol * std::abs(want);
      };
      INFO("gap " << kin.gap << " got " << out[0].normal << " want " << fn);
      CHECK(near(out[0].normal, fn));
      const double ct = ref.tangential_coefficient(kin.r_eff, kin.gap);
      CHECK(near(out[0].tangential.x, -ct * kin.v_t.x));
      CHECK(near(out[0].tangential.y, -ct * kin.v_t.y));
    }
  }
}

TEST_CASE("finite-volume factor: G_f -> 1 as V -> inf, G_f ~ V/(2 pi R* delta^2) as V -> 0") {
  const double r = 3e-4, d = 2e-4;
  auto force = [&](double volume) {
    PitoisLubrication<double> lub{
        .viscosity = 1, .gap_min = 1e-5, .gap_max = 1e-3, .coating_volume = volume};
    PairKinematics<double> kin{{0, 0, 1}, d, r, 1e-6, -1.0, {0, 0, 0}, 0, 1e-6};
    Vec3<double> h = Vec3<double>::zero();
    ChannelForce<double> out[1];
    lub.evaluate(kin, h, out);
    return out[0].normal;
  };
  const double flooded = 6 * M_PI * r * r / d;
  CHECK(force(std::numeric_limits<double>::infinity()) == dem_test::within(flooded, 1e-14));
  // G_f = 1 - (1 + x)^(-1/2), x = V / (pi R* delta^2) = 2.7e13: G_f^2 is 1 - 3.9e-7.
  CHECK(force(1e3) == dem_test::within(flooded, 1e-6));
  // Small V: 1 - (1+x)^(-1/2) = x/2 - 3x^2/8 ...: relative error ~ (3/4) x at x = 1e-4.
  const double v_small = 1e-4 * M_PI * r * d * d;
  const double gf = v_small / (2 * M_PI * r * d * d);
  CHECK(force(v_small) == dem_test::within(flooded * gf * gf, 2e-4));
}

TEST_CASE("two spheres approaching under the viscous force follow the analytic v(delta)") {
  // Normal lubrication only (head-on, no contact before gap_min): m* dv/d(delta) = -c(delta)/delta
  // with c = 6 pi eta R*^2 G_f^2. G_f = 1: v = v0 - (6 pi eta R*^2 / m*) ln(delta0/delta);
  // finite V: the integral done independently by Simpson's rule.
  using T = double;
  for (double volume : {std::numeric_limits<double>::infinity(), 5e-11}) {
    const double eta = 0.02, gmin = 1.25e-5, gmax = 1.25e-3, r1 = 6e-4, r2 = 5e-4;
    Material m{"glass", 1e7, 0.3, 2650, 0.8, 0.5};
    PitoisLubrication<T> lub{
        .viscosity = eta, .gap_min = gmin, .gap_max = gmax, .coating_volume = volume};
    auto eng = test::closed_box<T>(Lubricated<T>(HertzMindlin<T>({m}, {}), lub));
    const double gap0 = 1.0e-3, v0 = 0.2;
    eng.particles.add(0, 0, 0, r1, 2650);
    eng.particles.add(r1 + r2 + gap0, 0, 0, r2, 2650);
    eng.particles.vx = {v0 / 2, -v0 / 2};
    const double m1 = eng.particles.mass[0], m2 = eng.particles.mass[1], ms = m1 * m2 / (m1 + m2);
    const double rs = r1 * r2 / (r1 + r2);
    eng.dt = 2e-7;
    eng.setup();
    const Eq4 ref{eta, gmin, gmax, volume};
    auto predicted = [&](double delta) { // v(delta) = v0 - (1/m*) int_delta^delta0 c(s)/s ds
      const int n = 2000;
      const double a = std::log(delta), b = std::log(gap0), h = (b - a) / n;
      double sum = 0;
      for (int k = 0; k <= n; ++k) {
        const double s = std::exp(a + k * h), g = ref.gf(rs, s);
        sum += (k == 0 || k == n ? 1 : (k % 2 ? 4 : 2)) * 6 * M_PI * eta * rs * rs * g * g;
      }
      return v0 - sum * h / 3 / ms; // ds/s = d(ln s)
    };
    int checked = 0;
    for (int s = 0; s < 200000; ++s) {
      eng.step();
      const double gap = (eng.particles.x[1] - eng.particles.x[0]) - r1 - r2;
      const double v = eng.particles.vx[0] - eng.particles.vx[1];
      if (gap < gmin || v <= 0) break;
      if (s % 500 == 0) {
        // Velocity Verlet with the force at the half-step velocity: error O(dt) per unit ln(delta)
        // change times the force rate; dt = 0.2 us keeps it below 0.2% of v0 here.
        CHECK(v == dem_test::within(predicted(gap), 2e-3 * v0 / std::max(v, 1e-3 * v0)));
        ++checked;
      }
    }
    CHECK(checked > 10);
  }
}

TEST_CASE_TEMPLATE("the pair stage acts on pairs just inside gap_max and on none just outside", T,
                   float, double) {
  // 32 head-on pairs on a grid (3.5 mm apart, beyond the list range 2.55 mm, so each sphere has
  // one partner), every third at gap = gap_max (1 - 1e-4), the others at gap_max (1 + 1e-4): the
  // screen (|r|^2 against (ra + rb + gap_max)^2) must keep the first and drop the second, on the
  // SIMD path (32 entries: full blocks of 8 or 16) and the scalar one. The margin 1.25e-7 m is
  // ~500x the rounding of a float position of ~2 mm (2.3e-10 m).
  const double eta = 0.5, gmin = 1.25e-4, gmax = 1.25e-3, r1 = 6e-4, r2 = 5e-4, v0 = 0.1;
  for (Path path : {Path::simd, Path::scalar}) {
    Material m{"glass", 1e7, 0.3, 2650, 0.8, 0.5};
    PitoisLubrication<T> lub{.viscosity = T(eta), .gap_min = T(gmin), .gap_max = T(gmax)};
    auto eng = test::closed_box<T>(Lubricated<T>(HertzMindlin<T>({m}, {}), lub));
    eng.path = path;
    constexpr int pairs = 32;
    for (int k = 0; k < pairs; ++k) {
      const double y = -0.014 + 3.5e-3 * (k % 8), z = -0.007 + 3.5e-3 * (k / 8);
      const double gap = gmax * (k % 3 == 0 ? 1 - 1e-4 : 1 + 1e-4);
      eng.particles.add(T(0), T(y), T(z), T(r1), T(2650));
      eng.particles.add(T(r1 + r2 + gap), T(y), T(z), T(r2), T(2650));
      eng.particles.vx.end()[-2] = T(v0 / 2), eng.particles.vx.end()[-1] = T(-v0 / 2);
    }
    eng.setup(); // sorts by cell and evaluates the forces at the start velocities
    const auto& p = eng.particles;
    std::vector<std::size_t> slot(p.size());
    for (std::size_t s = 0; s < p.size(); ++s)
      slot[std::size_t(p.id[s])] = s;
    const Eq4 ref{eta, gmin, gmax, std::numeric_limits<double>::infinity()};
    const double rs = r1 * r2 / (r1 + r2);
    // Eq. 4 at the gap of the stored positions; the force's roundings: a few ulp of 1/delta.
    const double tol = std::is_same_v<T, float> ? 1e-5 : 1e-12;
    for (int k = 0; k < pairs; ++k) {
      const std::size_t a = slot[std::size_t(2 * k)], b = slot[std::size_t(2 * k + 1)];
      const double gap = double(p.x[b]) - double(p.x[a]) - r1 - r2;
      const double want = std::abs(ref.normal(rs, gap, v0)); // on each sphere, along x
      INFO("pair " << k << " gap " << gap << " path " << int(path) << " fx " << p.fx[a]);
      REQUIRE((gap < gmax) == (k % 3 == 0));
      if (gap < gmax) {
        CHECK(std::abs(std::abs(double(p.fx[a])) - want) <= tol * want);
        CHECK(std::abs(std::abs(double(p.fx[b])) - want) <= tol * want);
      } else {
        CHECK(p.fx[a] == 0);
        CHECK(p.fx[b] == 0);
      }
      CHECK(p.fy[a] == 0);
      CHECK(p.fz[a] == 0);
      CHECK(p.fy[b] == 0);
      CHECK(p.fz[b] == 0);
    }
  }
}
