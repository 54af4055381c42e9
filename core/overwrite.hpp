#pragma once
// Sizing a per-entry array whose old contents need not survive a growth: a list only grows as a
// new generation, whose first evaluation writes every record, channel force and damping term
// (its zero lanes start afresh; an element new here is zero, as a skipped lane's must be), and
// whose entries (a, b; a pruned list's candidate indices), history and incidence (first,
// incident) are filled anew.
#include <cstddef>

namespace dem {

// Sizes v to n elements. Past its capacity the old storage is freed before the new is touched,
// so the array is never held twice (std::vector's growth copies into the new block first: at
// 1e6 lubricated spheres the records alone are 1.1 GB, the peak's transient in a rebuild,
// BENCHMARKS.md session 14), and it grows with an eighth to spare, so a pruned list whose length
// wanders by a little reallocates rarely. Elements are value-initialised only where new.
template <class V>
void resize_for_overwrite(V& v, std::size_t n) {
  if (n > v.capacity()) {
    V().swap(v);
    v.reserve(n + n / 8);
  }
  v.resize(n);
}

} // namespace dem
