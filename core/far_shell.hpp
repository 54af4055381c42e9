#pragma once
// One shell of the far field (Engine::far_field): the pairs beyond `gap` (m), up to the next
// shell's, evaluated every `every` force evaluations and held in between; and the rule that holds
// each shell as long as the explicit step allows (held_shells).
#include <algorithm>
#include <cmath>
#include <concepts>
#include <vector>

namespace dem {

template <std::floating_point T>
struct FarShell {
  T gap = 0;
  int every = 1;
  bool operator==(const FarShell&) const = default;
};

// Why a far field cannot run with an engine's model and settings (Engine::far_field_block).
enum class FarFieldBlock {
  none,         // it can
  contact_only, // the model acts only in contact: nothing beyond a gap to hold
  implicit,     // backward Euler solves with every pair's damping at every step
  unpruned,     // no pruned pair list, so no far lists (NeighborList, pruning)
};

// The shells of a far field of a damping force (multiple time stepping). A damping force held for
// K steps damps as an explicit step of K dt would (over a hold, dv = -(c/m*) v K dt), so K dt is
// held to the explicit limit at the shell's gap, `limit_s(gap)` (s; infinite where nothing
// damps). Shell 0 starts at `far_gap`, shell s at 2^s max(far_gap, unit_gap) (unit_gap: the gap
// below which the force stops growing, lubrication's gap_min), up to `shells` shells below
// `gap_max`: a wider gap's limit is longer, as its force is weaker. Shell 0 is held for K_0 steps:
// `every` (>= 2), or under auto (every = 0) the largest K <= 8 within half its limit; shell s for
// K_0 times its limit over shell 0's (floor; each shell at the same fraction of its own limit),
// auto also keeping it within half its own limit (where dt passes half of shell 0's, K_0 = 1).
// Since floor(K_0 l_s/l_0) dt <= (l_s/l_0) K_0 dt, every shell is within its limit when shell 0
// is. A shell held no longer than the one inside it (shell 0: than every step) joins it; every =
// 1 holds none (every pair at every step).
template <std::floating_point T, class Limit>
std::vector<FarShell<T>> held_shells(double far_gap, double unit_gap, double gap_max, int shells,
                                     int every, double dt, Limit limit_s) {
  std::vector<FarShell<T>> held;
  if (every == 1) return held;
  const double limit0 = limit_s(far_gap);
  const double k0 = every > 1 ? every : std::clamp(std::floor(0.5 * limit0 / dt), 1.0, 8.0);
  int held_inside = 1; // the hold of the shell inside (the near list: every step)
  for (int s = 0; s < shells; ++s) {
    const double gap = s == 0 ? far_gap : std::ldexp(std::max(far_gap, unit_gap), s);
    if (!(T(gap) < T(gap_max))) break; // as stored: a float gap may round up to gap_max
    const double limit = limit_s(gap);
    // Nothing damps (an infinite limit): every shell as the first, so one shell.
    const double ratio = limit0 > 0 && std::isfinite(limit0) ? limit / limit0 : 1.0;
    const double k = every > 1 ? std::floor(k0 * ratio)
                               : std::min(std::floor(k0 * ratio), std::floor(0.5 * limit / dt));
    if (k > held_inside) held.push_back({T(gap), int(k)}), held_inside = int(k);
  }
  return held;
}

} // namespace dem
