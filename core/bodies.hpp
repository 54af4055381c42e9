#pragma once
// Rigid wall bodies made of glued particles. Each axis of a body is either driven (its velocity is
// prescribed) or free (it moves under the summed particle forces plus an external load, e.g. the
// imposed normal stress of the shear cell). Bodies translate only: wall particles never rotate.
#include <array>
#include <concepts>
#include <vector>

namespace dem {

template <std::floating_point T>
struct RigidBody {
  std::array<T, 3> velocity{0, 0, 0}; // m/s; held fixed on driven axes
  std::array<bool, 3> free_axis{false, false, false};
  T mass = 1;                               // kg, used on free axes
  std::array<T, 3> external_force{0, 0, 0}; // N, e.g. sigma * area on the loaded wall
  T damping = 0;                            // N s/m on free axes (optional, damps wall rattling)
  std::array<T, 3> force{0, 0, 0};          // N, summed from member particles each step
  std::array<T, 3> displacement{0, 0, 0};   // m since the start (walls are rigid: one number)
};

template <std::floating_point T>
using Bodies = std::vector<RigidBody<T>>;

} // namespace dem
