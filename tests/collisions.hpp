#pragma once
// Two-body scenes for the contact-model tests: a sphere against a sphere or against a plane, in a
// closed box with no gravity, run until the contact has ended.
#include "core/engine.hpp"
#include "models/compose.hpp"
#include <cmath>

namespace dem::test {

struct HertzPrediction {
  double delta_max, t_contact, f_max;
};

// Elastic Hertz impact at relative speed v (PHYSICS.md): delta_max = (15 m* v^2/(16 E* sqrt
// R*))^(2/5), t_c = 2.9433 delta_max / v, F_max = (4/3) E* sqrt(R*) delta_max^(3/2).
inline HertzPrediction hertz_impact(double e_star, double r_star, double m_star, double v) {
  const double d = std::pow(15 * m_star * v * v / (16 * e_star * std::sqrt(r_star)), 0.4);
  return {d, 2.9433 * d / v, 4.0 / 3.0 * e_star * std::sqrt(r_star) * std::pow(d, 1.5)};
}

template <class T, class Model>
Engine<T, Model> closed_box(Model m) {
  Engine<T, Model> e(std::move(m));
  e.box.lower = {T(-0.02), T(-0.02), T(-0.02)};
  e.box.upper = {T(0.02), T(0.02), T(0.02)};
  e.box.periodic = {false, false, false};
  e.skin = T(1e-4);
  return e;
}

struct ImpactRecord {
  double contact_time = 0, max_overlap = 0;
  bool ended = false;
};

// Steps until the overlap has been positive and is again <= 0, recording duration and peak.
template <class E, class Overlap>
ImpactRecord run_impact(E& e, Overlap&& overlap, long max_steps) {
  ImpactRecord r;
  bool touching = false;
  for (long s = 0; s < max_steps; ++s) {
    e.step();
    const double d = overlap();
    if (d > 0)
      touching = true, r.contact_time += double(e.dt), r.max_overlap = std::max(r.max_overlap, d);
    else if (touching)
      return r.ended = true, r;
  }
  return r;
}

} // namespace dem::test
