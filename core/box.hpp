#pragma once
// The simulation box: periodic (minimum image) in the axes that say so, bounded in the others.
#include <array>
#include <cmath>
#include <concepts>

namespace dem {

template <std::floating_point T>
struct Box {
  std::array<T, 3> lower{0, 0, 0}, upper{1, 1, 1};
  std::array<bool, 3> periodic{true, true, false};

  T length(int a) const { return upper[a] - lower[a]; }
  // Shortest periodic image of a separation component along axis a. A multiply by 1/L (as in
  // the pair stage), which a loop over many separations computes once.
  T minimum_image(T d, int a) const {
    if (!periodic[a]) return d;
    const T L = length(a);
    return d - L * std::nearbyint(d * (T(1) / L));
  }
  // Maps a coordinate into [lower, upper) along a periodic axis.
  T wrap(T c, int a) const {
    if (!periodic[a]) return c;
    const T L = length(a);
    c -= L * std::floor((c - lower[a]) / L);
    return c >= upper[a] ? c - L : c;
  }
};

} // namespace dem
