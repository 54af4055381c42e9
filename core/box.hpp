#pragma once
// The simulation box: periodic (minimum image) in the axes that say so, bounded in the others.
#include "core/simd.hpp"
#include <array>
#include <cmath>
#include <concepts>

namespace dem {

template <std::floating_point T>
struct Box {
  std::array<T, 3> lower{0, 0, 0}, upper{1, 1, 1};
  std::array<bool, 3> periodic{true, true, false};

  T length(int a) const { return upper[a] - lower[a]; }
  // Shortest periodic image of a separation component along axis a (simd::nearest_image).
  T minimum_image(T d, int a) const {
    if (!periodic[a]) return d;
    return simd::nearest_image(d, length(a), T(1) / length(a));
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
