#pragma once
// One shell of the far field (Engine::far_field): the pairs beyond `gap` (m), up to the next
// shell's, evaluated every `every` force evaluations and held in between.
#include <concepts>

namespace dem {

template <std::floating_point T>
struct FarShell {
  T gap = 0;
  int every = 1;
  bool operator==(const FarShell&) const = default;
};

} // namespace dem
