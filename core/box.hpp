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

// Nearest images of separation components with 1/L computed once, in SIMD lanes or scalars (the
// arithmetic of Box::minimum_image); an open axis keeps its component. With within_reach, the one
// pair test of the list build, the prune and the pair stage's screen.
template <std::floating_point T>
struct NearestImages {
  explicit NearestImages(const Box<T>& box) {
    for (int a = 0; a < 3; ++a)
      periodic[a] = box.periodic[a], length[a] = box.length(a), inv_length[a] = T(1) / length[a];
  }
  template <class V>
  V operator()(const V& d, int a) const {
    return periodic[a] ? simd::nearest_image(d, length[a], inv_length[a]) : d;
  }
  std::array<bool, 3> periodic;
  std::array<T, 3> length, inv_length;
};

// Whether two spheres at squared centre distance r2 are within reach: |r| < contact + extra
// (contact: the sum of their radii; extra: how far past contact, m), compared squared.
template <class V, class E>
inline auto within_reach(const V& r2, const V& contact, const E& extra) {
  const V reach = contact + V(extra);
  return r2 < reach * reach;
}

} // namespace dem
