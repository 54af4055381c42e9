#pragma once
// A flat rigid wall: the half-space on the side its unit normal points to is where particles live.
#include <array>
#include <concepts>

namespace dem {

template <std::floating_point T>
struct Plane {
  std::array<T, 3> point{0, 0, 0};
  std::array<T, 3> normal{0, 0, 1}; // unit, pointing into the particles' side
  int material = 0;
};

} // namespace dem
