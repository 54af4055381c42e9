#pragma once
// Checks of a state before any step runs: every message names the particle and the value.
#include "core/box.hpp"
#include "core/error.hpp"
#include "core/particles.hpp"
#include <cmath>

namespace dem {

template <std::floating_point T>
void validate_state(Particles<T>& p, const Box<T>& box) {
  for (std::size_t k = 0; k < p.size(); ++k) {
    if (!(p.radius[k] > 0))
      throw InputError(
          fmt::format("particle {}: radius = {} m; allowed: radius > 0", p.id[k], p.radius[k]));
    if (!(p.mass[k] > 0) || !std::isfinite(p.mass[k]))
      throw InputError(
          fmt::format("particle {}: mass = {} kg; allowed: finite mass > 0", p.id[k], p.mass[k]));
  }
  const char* names[] = {"x",  "y",      "z",    "vx",       "vy",         "vz", "wx",
                         "wy", "wz",     "fx",   "fy",       "fz",         "tx", "ty",
                         "tz", "radius", "mass", "inv_mass", "inv_inertia"};
  int field = -1;
  p.for_each_field([&](auto& v) {
    using V = typename std::decay_t<decltype(v)>::value_type;
    if constexpr (std::is_floating_point_v<V>) {
      ++field;
      for (std::size_t k = 0; k < v.size(); ++k)
        if (!std::isfinite(v[k]))
          throw InputError(fmt::format("particle {}: {} = {}; allowed: a finite number", p.id[k],
                                       names[field], v[k]));
    }
  });
  for (std::size_t k = 0; k < p.size(); ++k) {
    const T c[3] = {p.x[k], p.y[k], p.z[k]};
    for (int a = 0; a < 3; ++a)
      if (!box.periodic[a] && (c[a] < box.lower[a] || c[a] > box.upper[a]))
        throw InputError(
            fmt::format("particle {}: {} = {} m is outside the box; allowed: {} <= {} <= {} m",
                        p.id[k], "xyz"[a], c[a], box.lower[a], "xyz"[a], box.upper[a]));
  }
}

} // namespace dem
