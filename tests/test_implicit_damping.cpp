// Backward-Euler integration of the lubrication force (core/implicit_damping.hpp) against the
// exact discrete solutions of damped two-body problems, and its stability where the explicit
// scheme's limit dt < 2 m*/c is exceeded tenfold.
#include "collisions.hpp"
#include "relative.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>
#include <limits>
#include <omp.h>
#include <random>

using namespace dem;

namespace {
// Lubrication alone (no contact force), so overlapping spheres feel only the viscous force, held
// at delta = gap_min: a constant damping coefficient while the gap stays below gap_min.
PitoisLubrication<double> viscous(double eta) {
  return {.viscosity = eta, .gap_min = 1e-4, .gap_max = 1e-3};
}

struct HeadOn {
  Engine<double, PitoisLubrication<double>> e;
  double m_eff, c;  // kg, N s/m
  double momentum0; // kg m/s
  explicit HeadOn(DampingScheme scheme, double a) : e(test::closed_box<double>(viscous(0.5))) {
    const double r = 5e-4;
    e.particles.add(0, 0, 0, r, 2650);
    e.particles.add(2 * r, 0, 0, r, 2650); // touching: delta = gap_min
    e.particles.vx = {1e-4, -1e-4};        // moves the gap by < 1e-6 m in all: c stays constant
    const double m = e.particles.mass[0];
    m_eff = m / 2;
    const double rs = r / 2;
    c = 6 * M_PI * 0.5 * rs * rs / 1e-4; // Eq. 4, G_f = 1, delta = gap_min
    e.dt = a * m_eff / c;                // a = dt c / m*
    e.damping_scheme = scheme;
    e.implicit.tolerance = 1e-9; // below the default 1e-6, for the tight checks below
    e.setup();
    momentum0 = m * (e.particles.vx[0] + e.particles.vx[1]);
  }
  double u() const { return e.particles.vx[0] - e.particles.vx[1]; }
};
} // namespace

TEST_CASE("head-on pair, constant damping: each half-kick divides u by 1 + (dt/2) c/m*") {
  // The exact discrete solution of backward-Euler half-kicks (core/implicit_damping.hpp) is
  // u_n = u_0 (1 + a/2)^(-2n), a = dt c/m*, at any a. The conjugate-gradient solve of this 2-body
  // system is exact after a few iterations (few distinct eigenvalues) and stops at a relative
  // residual of 1e-9: 1e-9 per step bounds the relative error.
  for (double a : {0.01, 1.0, 20.0}) {
    INFO("a = dt c/m* = " << a);
    HeadOn s(DampingScheme::backward_euler, a);
    const double u0 = s.u();
    const int steps = 40;
    for (int n = 1; n <= steps; ++n) {
      s.e.step();
      const double want = u0 * std::pow(1 + a / 2, -2 * n);
      CHECK(s.u() == dem_test::within(want, 1e-9 * n));
      CHECK(s.u() > 0); // monotone: never overshoots through zero
    }
    // Internal forces: total momentum is conserved to the solve's tolerance (1e-9 of m u0).
    const double m = s.e.particles.mass[0];
    CHECK(std::abs(m * (s.e.particles.vx[0] + s.e.particles.vx[1]) - s.momentum0) <=
          1e-9 * m * u0 * steps);
  }
  // Small a: the scheme converges to the exact exp(-c t/m*). ln of the ratio is
  // 2n (ln(1 + a/2) - a/2) ~ -n a^2/4, the first-order error of backward Euler.
  const double a = 0.01;
  HeadOn s(DampingScheme::backward_euler, a);
  const double u0 = s.u();
  const int n = 100; // c t/m* = 1
  for (int k = 0; k < n; ++k)
    s.e.step();
  const double log_error = std::log(s.u() / (u0 * std::exp(-a * n)));
  CHECK(std::abs(log_error) <= 1.05 * n * a * a / 4);
  CHECK(std::abs(log_error) >= 0.95 * n * a * a / 4); // and it is that error, not another
}

TEST_CASE("head-on pair at a = dt c/m* = 10: explicit Verlet grows by (1 - a) per step") {
  // Explicit: the force at the half-step velocity gives u_(n+1/2) = (1 - a) u_(n-1/2): unstable
  // for a > 2, the limit shear_cell enforces (dt < 2 m*/sum c). The same dt is stable implicitly.
  // Worked out: u_(1/2) = (1 - a/2) u_0 = -4 u_0, u_1 = -4 u_(1/2) = 16 u_0, u_(3/2) = 36 u_0,
  // u_2 = -144 u_0, u_(5/2) = -324 u_0, u_3 = 1296 u_0 (the gap moves < gap_min: c constant).
  HeadOn exp_(DampingScheme::explicit_verlet, 10);
  HeadOn imp(DampingScheme::backward_euler, 10);
  const double u0 = exp_.u();
  for (int k = 0; k < 3; ++k)
    exp_.e.step(), imp.e.step();
  CHECK(exp_.u() == dem_test::within(1296 * u0, 1e-12));
  CHECK(imp.u() == dem_test::within(u0 * std::pow(6.0, -6), 3e-9));
}

// PitoisLubrication::explicit_limit_s (the stable step shear_cell holds dt and each far shell's
// hold to) against the explicit scheme itself: a touching pair (delta = gap_min: constant
// coefficients) with one mode excited, whose half-step velocity the explicit steps multiply by
// 1 - a (the test above; a = dt c/m* = 2 dt/limit), and the full-step one by 1 - a/2 from it:
// u_n = (1 - a/2)^2 (1 - a)^(n-1) u_0, stable for a < 2, that is dt below the limit. At dt = 0.95
// and 1.05 limits (|1 - a| = 0.9 and 1.1) 100 steps decay or grow so, to 1e-6: at u0 = 1e-9 m/s
// the spheres move < 1e-10 m, so delta stays gap_min, and the pair turns by < 1e-7 rad (the
// slip's undamped drift), mixing the modes in the second order of that, far inside it. Normal:
// head-on, tangential term off (c = c_n); slip: the spheres slide past each other along y, where
// the tangential force also spins both (c = 3.5 c_t for equal spheres). One neighbour each.
TEST_CASE("explicit lubrication limit: explicit steps of either mode turn unstable just past it") {
  const double r = 5e-4, u0 = 1e-9;
  for (const bool slip : {false, true})
    for (const double fraction : {0.95, 1.05}) {
      INFO(std::string(slip ? "slip" : "normal") << " mode at " << fraction << " of the limit");
      PitoisLubrication<double> lub = viscous(0.5);
      lub.tangential = slip ? 1 : 0;
      Engine<double, PitoisLubrication<double>> e(test::closed_box<double>(lub));
      e.particles.add(0, 0, 0, r, 2650);
      e.particles.add(2 * r, 0, 0, r, 2650); // touching: delta = gap_min
      if (slip)
        e.particles.vy = {u0 / 2, -u0 / 2};
      else
        e.particles.vx = {u0 / 2, -u0 / 2};
      e.dt = fraction * lub.explicit_limit_s(2 * r, 2650, 0, 1);
      e.setup();
      // The mode's velocity: the approach, or the slip of the contact point (spins about z).
      const auto u = [&] {
        const auto& p = e.particles;
        return slip ? p.vy[0] - p.vy[1] + r * (p.wz[0] + p.wz[1]) : p.vx[0] - p.vx[1];
      };
      const double before = u();
      const int steps = 100;
      for (int k = 0; k < steps; ++k)
        e.step();
      const double a = 2 * fraction;
      const double growth = std::pow(1 - a / 2, 2) * std::pow(std::abs(1 - a), steps - 1);
      CHECK(std::abs(u() / before) == dem_test::within(growth, 1e-6));
    }
}

TEST_CASE("sphere sliding and spinning on a plane: translation and rotation damp together") {
  // Sphere-plane lubrication (R* = R, m* = m) with the sphere moving along x at a fixed height:
  // the contact-point slip u = v_x - l w_y obeys du/dt = -c_t (1/m + l^2/I) u, and the angular
  // momentum about the contact line, I w_y + m l v_x, is conserved (the force acts there).
  // Backward Euler keeps both exactly: u_n = u_0 (1 + a/2)^(-2n), a = dt c_t (1/m + l^2/I).
  Engine<double, PitoisLubrication<double>> e(test::closed_box<double>(viscous(0.5)));
  const double r = 5e-4, gap = 5e-5; // below gap_min: delta = gap_min, c_t constant
  e.planes.push_back({{0, 0, 0}, {0, 0, 1}});
  e.particles.add(0, 0, r + gap, r, 2650);
  e.particles.vx = {1e-3};
  e.particles.wy = {3.0};
  const double m = e.particles.mass[0], inertia = 0.4 * m * r * r, l = r + gap / 2;
  const double ct = 6 * M_PI * 0.5 * r * (8.0 / 15.0 * std::log(r / 1e-4) + 0.9588);
  const double a = 10;
  e.dt = a / (ct * (1 / m + l * l / inertia));
  e.damping_scheme = DampingScheme::backward_euler;
  e.implicit.tolerance = 1e-9;
  e.setup();
  auto slip = [&] { return e.particles.vx[0] - l * e.particles.wy[0]; };
  auto moment = [&] { return inertia * e.particles.wy[0] + m * l * e.particles.vx[0]; };
  const double u0 = slip(), L0 = moment();
  // The slip falls to 1e-16 of u0 in 10 steps, a difference of v_x and l w_y, which stay of their
  // first size: each step's two half-kicks and the difference round at eps of |v_x| + l |w_y|, so
  // beside the solve's 1e-9 per step of the slip stands a floor of n 4 eps of that (twice it here).
  const double v_scale = std::abs(e.particles.vx[0]) + l * std::abs(e.particles.wy[0]);
  for (int n = 1; n <= 10; ++n) {
    e.step();
    const double want = u0 * std::pow(1 + a / 2, -2 * n);
    CHECK(std::abs(slip() - want) <=
          1e-9 * n * std::abs(want) + 8 * n * std::numeric_limits<double>::epsilon() * v_scale);
    CHECK(moment() == dem_test::within(L0, 1e-9 * n));
    CHECK(e.particles.z[0] == dem_test::within(r + gap, 1e-15)); // no normal motion
  }
}

TEST_CASE("a dense random packing under lubrication at 10x the explicit limit only dissipates") {
  // Backward Euler contracts the kinetic energy (M-norm) in every half-kick: (M + hC) v' = M v
  // with C positive semi-definite gives |v'|_M <= |v|_M. So with lubrication alone the kinetic
  // energy must fall every step and total momentum stay where it was (periodic box, no external
  // force); explicitly, the same dt explodes. Tolerances from the solve's: its residual r is 1e-9
  // of |b| = |h F| <~ 10 |M v| here, so a kick may raise the energy by ~2e-8 of itself (bound
  // 1e-7), and move the momentum by sum r <= sqrt(3N) |r| ~ 5e-7 |M v|, 120 kicks: 6e-5 (bound).
  auto make = [](DampingScheme scheme) {
    Engine<double, PitoisLubrication<double>> e(viscous(10));
    test::random_spheres(e.particles, e.box, 300, 0.5, 7);
    e.box.periodic = {true, true, true};
    std::mt19937_64 rng(3);
    std::normal_distribution<double> v(0, 0.05), w(0, 50);
    for (std::size_t k = 0; k < e.particles.size(); ++k) {
      e.particles.vx[k] = v(rng), e.particles.vy[k] = v(rng), e.particles.vz[k] = v(rng);
      e.particles.wx[k] = w(rng), e.particles.wy[k] = w(rng), e.particles.wz[k] = w(rng);
    }
    // shear_cell's explicit limit for the smallest sphere (d = 1 mm) with 12 neighbours at
    // gap_min: 2 m*/(12 c), m* = m/2, c = 6 pi eta R*^2/gap_min, R* = d/4; ten times it.
    const double m = 2650 * M_PI / 6 * 1e-9, rs = 2.5e-4;
    e.dt = 10 * 2 * (m / 2) / (12 * 6 * M_PI * 10 * rs * rs / 1e-4);
    e.damping_scheme = scheme;
    e.implicit.tolerance = 1e-9;
    e.setup();
    return e;
  };
  auto kinetic = [](const auto& e) {
    const auto& p = e.particles;
    double k = 0;
    for (std::size_t i = 0; i < p.size(); ++i)
      k += 0.5 * p.mass[i] * (p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i] + p.vz[i] * p.vz[i]) +
           0.5 / p.inv_inertia[i] * (p.wx[i] * p.wx[i] + p.wy[i] * p.wy[i] + p.wz[i] * p.wz[i]);
    return k;
  };
  auto momentum = [](const auto& e) {
    const auto& p = e.particles;
    std::array<double, 3> s{0, 0, 0};
    for (std::size_t i = 0; i < p.size(); ++i)
      s[0] += p.mass[i] * p.vx[i], s[1] += p.mass[i] * p.vy[i], s[2] += p.mass[i] * p.vz[i];
    return s;
  };
  auto imp = make(DampingScheme::backward_euler);
  auto exp_ = make(DampingScheme::explicit_verlet);
  const double k0 = kinetic(imp);
  const auto p0 = momentum(imp);
  double scale = 0; // |M v|, the 3N-vector's norm, which the bound above is relative to
  for (std::size_t i = 0; i < imp.particles.size(); ++i) {
    const auto& p = imp.particles;
    scale += p.mass[i] * p.mass[i] * (p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i] + p.vz[i] * p.vz[i]);
  }
  scale = std::sqrt(scale);
  double k_last = k0;
  int max_iterations = 0;
  for (int s = 0; s < 60; ++s) {
    imp.step();
    const double k = kinetic(imp);
    REQUIRE(std::isfinite(k));
    CHECK(k <= k_last * (1 + 1e-7));
    k_last = k;
    max_iterations = std::max(max_iterations, imp.implicit.iterations);
  }
  CHECK(k_last < 0.5 * k0); // it does damp
  const auto p1 = momentum(imp);
  for (int a = 0; a < 3; ++a)
    CHECK(std::abs(p1[a] - p0[a]) <= 6e-5 * scale);
  // Explicit: stepped until it has grown a thousandfold (then stopped, before the positions run
  // away), which must happen within the same 60 steps.
  int s = 0;
  for (; s < 60 && kinetic(exp_) < 1e3 * k0; ++s)
    exp_.step();
  CHECK(s < 60);
  MESSAGE("conjugate-gradient iterations per half-kick, at most: " << max_iterations);
}

TEST_CASE("backward Euler gives bit-identical states on 1 and 2 threads") {
  // The solve's dot products are blocked sums in a fixed order and every per-particle sum walks
  // its interactions in list order, so the thread count cannot change a single bit. 6200 spheres
  // (3 reduction blocks of 2048) and a skin small enough for several list rebuilds (which re-sort
  // the particles) within the 40 steps. (Also the scene of the race check, `ctest --preset
  // threads`.)
  auto run = [&](int threads) {
    omp_set_num_threads(threads);
    Engine<double, PitoisLubrication<double>> e(viscous(10));
    test::random_spheres(e.particles, e.box, 6200, 0.5, 11);
    e.box.periodic = {true, true, true};
    std::mt19937_64 rng(5);
    std::normal_distribution<double> v(0, 0.5);
    for (std::size_t k = 0; k < e.particles.size(); ++k)
      e.particles.vx[k] = v(rng), e.particles.vy[k] = v(rng), e.particles.vz[k] = v(rng);
    e.dt = 2e-6;
    e.skin = 1e-5;
    e.damping_scheme = DampingScheme::backward_euler;
    e.setup();
    e.run(40);
    CHECK(e.neighbors.rebuild_count() >= 3);
    omp_set_num_threads(2);
    return e.particles;
  };
  const auto one = run(1), two = run(2);
  CHECK(one.id == two.id);
  CHECK(one.x == two.x);
  CHECK(one.vz == two.vz);
  CHECK(one.wy == two.wy);
}

TEST_CASE(
    "the solver's damping operator is the pair stage's force, symmetric, same on both paths") {
  // The mat-vec (forces_of) must give, at the particles' own velocities, the viscous force the
  // pair stage computed from the same state (pairs and a plane), for every interaction; the
  // operator C must be symmetric (u . C v = v . C u: it is J^T D J) for CG to apply; and its SIMD
  // and scalar paths must agree. Tolerances: the two computations differ in operation order only,
  // a few ulp of each term (1e-12 of the largest force; 1e-12 of |u||C||v| for the products).
  Engine<double, PitoisLubrication<double>> e(viscous(10));
  test::random_spheres(e.particles, e.box, 400, 0.45, 21);
  e.planes = {Plane<double>{{0, 0, 0}, {0, 0, 1}, 0}};
  std::mt19937_64 rng(9);
  std::normal_distribution<double> g(0, 1);
  auto random_twist = [&](double v_scale, double w_scale) {
    Twist<double> t;
    t.reset(e.particles.size());
    for (std::size_t k = 0; k < e.particles.size(); ++k)
      for (int a = 0; a < 6; ++a)
        t.c[std::size_t(a)][k] = (a < 3 ? v_scale : w_scale) * g(rng);
    return t;
  };
  const auto vel = random_twist(0.1, 100);
  auto& p = e.particles;
  for (std::size_t k = 0; k < p.size(); ++k) {
    p.vx[k] = vel.c[0][k], p.vy[k] = vel.c[1][k], p.vz[k] = vel.c[2][k];
    p.wx[k] = vel.c[3][k], p.wy[k] = vel.c[4][k], p.wz[k] = vel.c[5][k];
  }
  e.damping_scheme = DampingScheme::backward_euler;
  e.setup(); // re-sorts the particles by cell: read their velocities back in storage order
  REQUIRE(e.neighbors.planes.size() > 0);
  Twist<double> state;
  state.reset(p.size());
  for (std::size_t k = 0; k < p.size(); ++k) {
    const double v6[6] = {p.vx[k], p.vy[k], p.vz[k], p.wx[k], p.wy[k], p.wz[k]};
    for (std::size_t a = 0; a < 6; ++a)
      state.c[a][k] = v6[a];
  }
  Twist<double> sum;
  auto& solver = e.implicit;
  solver.forces_of(p, e.neighbors, e.pair_forces.damping, e.plane_forces.damping, state, sum);
  auto check_same = [](const auto& got, const auto& want) {
    double scale = 0;
    for (std::size_t q = 0; q < want.size(); ++q)
      scale = std::max({scale, std::abs(want.force(0, q).x), std::abs(want.force(0, q).y),
                        std::abs(want.force(0, q).z)});
    REQUIRE(got.size() == want.size());
    for (std::size_t q = 0; q < want.size(); ++q) {
      CHECK(std::abs(got.force(0, q).x - want.force(0, q).x) <= 1e-12 * scale);
      CHECK(std::abs(got.force(0, q).y - want.force(0, q).y) <= 1e-12 * scale);
      CHECK(std::abs(got.force(0, q).z - want.force(0, q).z) <= 1e-12 * scale);
      // the moment n x F_t (N)
      CHECK(std::abs(got.moment(q).x - want.moment(q).x) <= 1e-12 * scale);
      CHECK(std::abs(got.moment(q).y - want.moment(q).y) <= 1e-12 * scale);
      CHECK(std::abs(got.moment(q).z - want.moment(q).z) <= 1e-12 * scale);
    }
  };
  check_same(solver.pair_forces(), e.pair_forces);
  check_same(solver.plane_forces(), e.plane_forces);

  const auto u = random_twist(1, 1000), v = random_twist(1, 1000);
  auto apply = [&](const Twist<double>& x) { // C x = minus the damping forces of x
    Twist<double> y;
    solver.forces_of(p, e.neighbors, e.pair_forces.damping, e.plane_forces.damping, x, y);
    return y;
  };
  auto dot = [&](const Twist<double>& a, const Twist<double>& b, double& norm) {
    double d = 0;
    norm = 0;
    for (int c = 0; c < 6; ++c)
      for (std::size_t k = 0; k < p.size(); ++k)
        d -= a.c[std::size_t(c)][k] * b.c[std::size_t(c)][k],
            norm += std::abs(a.c[std::size_t(c)][k] * b.c[std::size_t(c)][k]);
    return d;
  };
  double n1, n2;
  const auto cu = apply(u), cv = apply(v);
  const double ucv = dot(u, cv, n1), vcu = dot(v, cu, n2);
  CHECK(std::abs(ucv - vcu) <= 1e-12 * std::max(n1, n2));
  CHECK(dot(u, cu, n1) >= 0); // u . C u: positive semi-definite C
  solver.path = Path::scalar;
  const auto cu_scalar = apply(u);
  for (std::size_t c = 0; c < 6; ++c) {
    double scale = 0;
    for (double y : cu.c[c])
      scale = std::max(scale, std::abs(y));
    for (std::size_t k = 0; k < p.size(); ++k)
      CHECK(std::abs(cu_scalar.c[c][k] - cu.c[c][k]) <= 1e-12 * scale);
  }
}

TEST_CASE("the implicit scheme is refused for a model without a linear damping part") {
  Material m{"glass", 1e7, 0.3, 2650, 0.8, 0.5};
  auto e = test::closed_box<double>(Dry<double>(HertzMindlin<double>({m}, {})));
  e.particles.add(0, 0, 0, 5e-4, 2650);
  e.damping_scheme = DampingScheme::backward_euler;
  CHECK_THROWS_WITH_AS(e.setup(), doctest::Contains("no linear damping part"), InputError);
}
