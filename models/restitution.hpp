#pragma once
// Tsuji-type damping eta_n = alpha sqrt(m* k_n) on a Hertz contact gives a restitution that depends
// on alpha alone (the scaling delta = a x, t = b tau removes E*, R*, m* and the impact speed).
// We solve that dimensionless collision, x'' = -max(x^(3/2) + alpha x^(1/4) x', 0), x(0) = 0,
// x'(0) = 1, for the alpha that returns the asked e, so the clipped (never attractive) normal force
// we use gives exactly the asked e, rather than relying on a fit made for the unclipped model
// (Marshall 2009's, used by LAMMPS' `damping tsuji`; `clipped = false` solves that model, whose
// force turns attractive near the end of contact).
#include <cmath>

namespace dem {

// Restitution of the dimensionless Hertz-Tsuji collision with damping factor alpha.
inline double hertz_restitution(double alpha, bool clipped = true) {
  double x = 0, v = 1;
  const double h = 2e-4; // RK4 in tau; contact lasts ~3 units: error << 1e-5 in e
  auto acc = [alpha, clipped](double xx, double vv) {
    const double xp = std::max(xx, 0.0);
    const double force = xp * std::sqrt(xp) + alpha * std::sqrt(std::sqrt(xp)) * vv;
    return clipped ? -std::max(force, 0.0) : -force;
  };
  for (int step = 0; step < 10'000'000; ++step) {
    const double k1x = v, k1v = acc(x, v);
    const double k2x = v + 0.5 * h * k1v, k2v = acc(x + 0.5 * h * k1x, v + 0.5 * h * k1v);
    const double k3x = v + 0.5 * h * k2v, k3v = acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v);
    const double k4x = v + h * k3v, k4v = acc(x + h * k3x, v + h * k3v);
    const double xn = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
    const double vn = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    // Once the force is clipped while separating it stays zero: the rebound speed is final.
    if (xn <= 0 || (clipped && vn < 0 && acc(xn, vn) == 0.0)) return -vn;
    x = xn, v = vn;
  }
  return 0; // alpha so large the spheres never separate
}

// alpha(e) by bisection, for the clipped model or (clipped = false) the unclipped one: e falls
// monotonically as alpha grows.
inline double tsuji_alpha(double restitution, bool clipped = true) {
  if (restitution >= 1) return 0;
  double lo = 0, hi = 1;
  while (hertz_restitution(hi, clipped) > restitution)
    hi *= 2;
  for (int it = 0; it < 60 && hi - lo > 1e-12 * hi; ++it) {
    const double mid = 0.5 * (lo + hi);
    (hertz_restitution(mid, clipped) > restitution ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

} // namespace dem
