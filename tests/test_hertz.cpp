// Hertz-Mindlin with Tsuji damping against the analytic results of PHYSICS.md.
#include "collisions.hpp"
#include "relative.hpp"
#include <doctest/doctest.h>
#include <random>

using namespace dem;

namespace {

Material glass(double e, double mu = 0.0, bool attractive_damping = false) {
  return Material{"glass", 1e7, 0.3, 2650, e, mu, attractive_damping};
}

// Head-on sphere-sphere impact: R1 = 0.6 mm, R2 = 0.5 mm, relative speed v; returns the record.
// `max_pull`: the largest force pulling the spheres together while they overlap (N; 0 if none).
template <class T>
test::ImpactRecord sphere_sphere(double e, double v, double steps_per_contact,
                                 double* v_rel_after = nullptr, bool attractive_damping = false,
                                 double* max_pull = nullptr) {
  auto eng = test::closed_box<T>(Dry<T>(HertzMindlin<T>({glass(e, 0, attractive_damping)}, {})));
  auto& p = eng.particles;
  const T r1 = T(6e-4), r2 = T(5e-4);
  p.add(T(0), T(0), T(0), r1, T(2650));
  p.add(r1 + r2 + T(1e-6), T(0), T(0), r2, T(2650));
  p.vx = {T(v / 2), T(-v / 2)};
  const double ms = double(p.mass[0]) * p.mass[1] / (p.mass[0] + p.mass[1]);
  const double rs = double(r1) * r2 / (r1 + r2);
  const double es = 1e7 / (2 * (1 - 0.09));
  eng.dt = T(test::hertz_impact(es, rs, ms, v).t_contact / steps_per_contact);
  eng.setup();
  double pull = 0;
  const auto rec = test::run_impact(
      eng,
      [&] {
        const double overlap = double(r1 + r2) - (double(p.x[1]) - p.x[0]);
        // Sphere 0 sits at -x of sphere 1: a pull on it points along +x.
        if (overlap > 0) pull = std::max(pull, double(p.fx[0]));
        return overlap;
      },
      long(20 * steps_per_contact));
  if (v_rel_after) *v_rel_after = double(p.vx[1]) - p.vx[0];
  if (max_pull) *max_pull = pull;
  return rec;
}

// The error |measured - e| of the head-on impact at 0.3 m/s with t_c/200 and t_c/1600 steps per
// contact, and the smaller of the two runs' largest pulls (sphere_sphere's max_pull).
struct RestitutionErrors {
  double at_200, at_1600, least_pull;
};
RestitutionErrors restitution_errors(double e, bool attractive_damping) {
  double err[2], pull[2];
  int k = 0;
  for (double n : {200.0, 1600.0}) {
    double v_after = 0;
    const double v = 0.3;
    REQUIRE(sphere_sphere<double>(e, v, n, &v_after, attractive_damping, &pull[k]).ended);
    INFO("e = " << e << ", steps per contact " << n << ", measured " << v_after / v);
    err[k++] = std::abs(v_after / v - e);
  }
  return {err[0], err[1], std::min(pull[0], pull[1])};
}

} // namespace

TEST_CASE_TEMPLATE("elastic head-on sphere-sphere impact: Hertz contact time and peak overlap", T,
                   float, double) {
  const double v = 0.5;
  std::vector<double> peak_err;
  for (double n : {50.0, 100.0, 200.0}) {
    auto rec = sphere_sphere<T>(1.0, v, n);
    REQUIRE(rec.ended);
    // Independent prediction for the same pair.
    const double m1 = 2650 * 4.0 / 3 * M_PI * std::pow(6e-4, 3),
                 m2 = 2650 * 4.0 / 3 * M_PI * std::pow(5e-4, 3);
    const auto h =
        test::hertz_impact(1e7 / (2 * 0.91), 6e-4 * 5e-4 / 11e-4, m1 * m2 / (m1 + m2), v);
    const double dt = h.t_contact / n;
    // Duration is counted in whole steps: within one step of the exact value (plus the O(dt^2)
    // integration error, far smaller at these resolutions).
    CHECK(std::abs(rec.contact_time - h.t_contact) <= 1.0 * dt + 1e-3 * h.t_contact);
    // The sampled peak misses the true one by at most delta_max (1 - cos(pi dt / t_c)) ~ 5/n^2.
    CHECK(rec.max_overlap <= h.delta_max * (1 + 1e-3));
    CHECK(rec.max_overlap >= h.delta_max * (1 - 5.0 / (n * n) - 1e-3));
    peak_err.push_back(std::abs(rec.max_overlap - h.delta_max));
  }
  CHECK(peak_err.back() < peak_err.front()); // converging as dt falls
}

TEST_CASE("elastic sphere-plane impact: Hertz with R* = R, m* = m and the plane's own modulus") {
  using T = double;
  Material ball = glass(1.0), wall{"steel", 2e8, 0.25, 7800, 1.0, 0.0};
  auto eng = test::closed_box<T>(Dry<T>(HertzMindlin<T>({ball, wall}, {})));
  const T r = 5e-4, v = 0.8;
  eng.particles.add(0, 0, r + 1e-6, r, 2650, 0);
  eng.particles.vz = {-v};
  eng.planes = {Plane<T>{{0, 0, 0}, {0, 0, 1}, 1}};
  const double es = 1 / ((1 - 0.09) / 1e7 + (1 - 0.0625) / 2e8);
  const auto h = test::hertz_impact(es, r, eng.particles.mass[0], v);
  eng.dt = h.t_contact / 200;
  eng.setup();
  const auto rec = test::run_impact(
      eng, [&] { return r - eng.particles.z[0]; }, 4000);
  REQUIRE(rec.ended);
  CHECK(std::abs(rec.contact_time - h.t_contact) <= eng.dt + 1e-3 * h.t_contact);
  CHECK(rec.max_overlap == dem_test::within(h.delta_max, 2e-3));
  CHECK(eng.particles.vz[0] == dem_test::within(v, 1e-3)); // elastic: e = 1
}

TEST_CASE("restitution measured from rebound converges to the asked e, for e in 0.1..0.95") {
  // The damping factor is solved for the clipped Hertz-Tsuji collision (to << 1e-5 in e), so the
  // only error is the time discretisation. The force is not smooth where contact begins and ends
  // (the damping's delta^(1/4)), which leaves velocity Verlet first order there. Two claims: at
  // t_c/200 the rebound speed is within 0.2% of the impact speed (|measured - e| <= 2e-3), and at
  // t_c/1600 the error has fallen at least 4-fold (first order: 8-fold; a factor 2 for the phase
  // at which contact begins and ends within a step, which does not fall monotonically with dt),
  // to a floor of 1e-5.
  for (double e : {0.1, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95}) {
    const auto r = restitution_errors(e, false);
    INFO("e = " << e << ": error " << r.at_200 << " at t_c/200, " << r.at_1600 << " at t_c/1600");
    CHECK(r.at_200 <= 2e-3);
    CHECK(r.at_1600 <= r.at_200 / 4 + 1e-5);
  }
  // And independent of the impact speed (the Tsuji scaling): e at 0.05 and 2 m/s agree.
  double lo = 0, hi = 0;
  sphere_sphere<double>(0.6, 0.05, 400, &lo);
  sphere_sphere<double>(0.6, 2.0, 400, &hi);
  CHECK(lo / 0.05 == dem_test::within(hi / 2.0, 2e-3));
}

TEST_CASE("the unclipped Hertz-Tsuji collision gives the e of the Marshall (2009) fit") {
  // Marshall's polynomial alpha(e) (times sqrt 2 for our m*: PHYSICS.md, as current LAMMPS)
  // fits the unclipped model, whose force turns attractive near the end of contact. Solving that
  // model for the fit's alpha must return e to the fit's accuracy: a sixth-order polynomial given
  // to 5 digits, here taken as 1% of e. The clipped model we use needs a larger alpha for the same
  // e (clipping drops the attraction that slows the rebound).
  for (double e : {0.1, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95}) {
    const double fit = std::sqrt(2.0) * (1.2728 - 4.2783 * e + 11.087 * e * e -
                                         22.348 * std::pow(e, 3) + 27.467 * std::pow(e, 4) -
                                         18.022 * std::pow(e, 5) + 4.8218 * std::pow(e, 6));
    INFO("e = " << e << ", alpha of the fit " << fit << ", ours (clipped) " << tsuji_alpha(e));
    CHECK(hertz_restitution(fit, false) == dem_test::within(e, 0.01));
    CHECK(tsuji_alpha(e) > fit);
  }
}

TEST_CASE("attractive damping: the dashpot pulls before separation, and the rebound gives e") {
  // With attractive_damping the normal force is not clipped (LAMMPS' `damping tsuji` without
  // `limit_damping`), and alpha(e) is solved for that model. The same claims as for the clipped
  // model hold, for the same reason (first order in dt where contact ends): |measured - e| <=
  // 2e-3 at t_c/200, and 4x less at t_c/1600. And the force must pull near the end of contact:
  // at separation the spring force is zero and the dashpot's -eta_n v_n is positive along the
  // pull for v_n > 0; the clipped model never pulls.
  for (double e : {0.3, 0.5, 0.8}) {
    const auto r = restitution_errors(e, true);
    INFO("e = " << e << ": error " << r.at_200 << " at t_c/200, " << r.at_1600 << " at t_c/1600");
    CHECK(r.least_pull > 0); // both runs pull
    CHECK(r.at_200 <= 2e-3);
    CHECK(r.at_1600 <= r.at_200 / 4 + 1e-5);
    CHECK(restitution_errors(e, false).least_pull == 0);
    // The attraction slows the rebound, so the same e needs less damping than when clipped.
    CHECK(tsuji_alpha(e, false) < tsuji_alpha(e));
  }
}

TEST_CASE("oblique sphere-plane impacts follow the Mindlin-Coulomb regimes") {
  using T = double;
  const double mu = 0.3, e = 0.7, r = 5e-4, vn = 0.5;
  for (double angle_deg : {10.0, 30.0, 45.0, 60.0, 75.0, 85.0}) {
    auto eng = test::closed_box<T>(Dry<T>(HertzMindlin<T>({glass(e, mu)}, {})));
    const double vt = vn * std::tan(angle_deg * M_PI / 180);
    eng.particles.add(0, 0, r + 1e-7, r, 2650);
    eng.particles.vx = {vt};
    eng.particles.vz = {-vn};
    eng.planes = {Plane<T>{{0, 0, 0}, {0, 0, 1}, 0}};
    const auto h = test::hertz_impact(1e7 / (2 * 0.91), r, eng.particles.mass[0], vn);
    eng.dt = h.t_contact / 400;
    eng.setup();
    const auto rec = test::run_impact(
        eng, [&] { return r - eng.particles.z[0]; }, 20000);
    REQUIRE(rec.ended);
    const double dvt = eng.particles.vx[0] - vt; // change of tangential velocity
    const double wr = eng.particles.wy[0] * r;   // spin acquired (y-axis for motion along +x)
    const double impulse = mu * (1 + e) * vn;    // Coulomb bound on |dvt|: mu * normal impulse / m
    INFO("incidence " << angle_deg << " deg: dvt " << dvt << ", R w " << wr);
    CHECK(std::abs(dvt) <= impulse * (1 + 1e-3)); // never more than Coulomb allows
    CHECK(eng.particles.vz[0] == dem_test::within(e * vn, 5e-3));
    // Gross sliding throughout when the initial slip exceeds (7/2) mu (1+e) vn (solid sphere):
    // dvt = -mu (1+e) vn and R w = (5/2) mu (1+e) vn exactly (Coulomb on the normal impulse).
    if (vt > 3.5 * impulse * 1.05) {
      CHECK(dvt == dem_test::within(-impulse, 5e-3));
      // The torque acts at the contact point, lever R - delta/2: the spin is smaller by at most
      // delta_max / (2R) (elastic delta_max bounds the damped one).
      CHECK(wr <= 2.5 * impulse * (1 + 5e-3));
      CHECK(wr >= 2.5 * impulse * (1 - h.delta_max / (2 * r) - 5e-3));
    } else {
      // Sticking part of the contact: less tangential impulse than full sliding gives, and no
      // more than a full reversal of the contact point's slip (tangential restitution 1, the
      // most an elastic spring can return): |dvt| <= (1 + 1) (2/7) vt for a solid sphere.
      CHECK(std::abs(dvt) < impulse);
      CHECK(std::abs(dvt) <= 4.0 / 7 * vt * (1 + 1e-3));
    }
  }
}

TEST_CASE_TEMPLATE("the frictionless model (no history, no rotation) = HertzMindlin at mu_p = 0", T,
                   float, double) {
  // Scene: 343 spheres converging from a jittered lattice (contacts form and break, the list is
  // rebuilt). At mu_p = 0 the frictional model's tangential force is capped to zero, so its
  // torques vanish and the spins stay 0: both models must give the same trajectory (bound
  // below).
  const Material m{"glass", 1e7, 0.3, 2650, 0.8, 0.0};
  auto fill = [](auto& e) {
    e.box.lower = {T(-0.05), T(-0.05), T(-0.05)};
    e.box.upper = {T(0.05), T(0.05), T(0.05)};
    e.box.periodic = {false, false, false};
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(-1, 1), diameter(1e-3, 1.5e-3);
    for (int a = 0; a < 7; ++a)
      for (int b = 0; b < 7; ++b)
        for (int c = 0; c < 7; ++c) {
          const auto k = e.particles.add(
              T((a - 3) * 1.55e-3 + 2e-5 * u(rng)), T((b - 3) * 1.55e-3 + 2e-5 * u(rng)),
              T((c - 3) * 1.55e-3 + 2e-5 * u(rng)), T(diameter(rng) / 2), T(2650));
          e.particles.vx[k] = T(-40 * e.particles.x[k] + 0.01 * u(rng));
          e.particles.vy[k] = T(-40 * e.particles.y[k] + 0.01 * u(rng));
          e.particles.vz[k] = T(-40 * e.particles.z[k] + 0.01 * u(rng));
        }
    e.dt = T(2e-6);
    e.setup();
    e.run(3000);
  };
  Engine<T, Dry<T>> frictional(Dry<T>(HertzMindlin<T>({m}, {})));
  Engine<T, DryFrictionless<T>> frictionless(DryFrictionless<T>(HertzMindlin<T, false>({m}, {})));
  fill(frictional), fill(frictionless);
  std::size_t touching = 0;
  for (std::size_t q = 0; q < frictional.pair_forces.size(); ++q)
    touching += frictional.pair_forces.force(0, q).x != 0;
  CHECK(touching > 50); // the scene is dense enough to test something
  CHECK(frictional.neighbors.rebuild_count() > 1);
  const auto &p = frictional.particles, &q = frictionless.particles;
  REQUIRE(p.size() == q.size());
  // Same particles in the same order, no spin in either, and the same trajectory up to
  // round-off. The two instantiations may contract multiply-adds differently (FMA): the
  // trajectories start to differ by an ulp and the collisions amplify it. What the claim must
  // tell apart is a physical difference (friction or spin acting), which would move particles by
  // 1e-3 d or more; the bound is a fraction r of the scales (d = 1.25 mm, v_max = 0.15 m/s) with
  // r = 1e-9 in double (far above the amplified round-off of 3000 steps, ~1e-16 m and 1e-12 m/s
  // seen) and 1000 eps in float (its positions resolve only ~1e-7 d), far below physics either way.
  const double r = std::max(1e-9, 1e3 * double(std::numeric_limits<T>::epsilon()));
  const double dx_bound = r * 1.25e-3, dv_bound = r * 0.15;
  double dx = 0, dv = 0;
  std::size_t differ = 0;
  for (std::size_t k = 0; k < p.size(); ++k) {
    differ += p.id[k] != q.id[k] || p.wx[k] != 0 || p.wy[k] != 0 || p.wz[k] != 0;
    dx = std::max({dx, std::abs(double(p.x[k]) - q.x[k]), std::abs(double(p.y[k]) - q.y[k]),
                   std::abs(double(p.z[k]) - q.z[k])});
    dv = std::max({dv, std::abs(double(p.vx[k]) - q.vx[k]), std::abs(double(p.vy[k]) - q.vy[k]),
                   std::abs(double(p.vz[k]) - q.vz[k])});
  }
  CHECK(differ == 0);
  CHECK(dx <= dx_bound);
  CHECK(dv <= dv_bound);
  // The frictional model refuses nothing; the frictionless one refuses a friction it would ignore.
  using Frictionless = HertzMindlin<T, false>;
  CHECK_THROWS_AS(Frictionless({Material{"g", 1e7, 0.3, 2650, 0.8, 0.5}}, {}), InputError);
}
