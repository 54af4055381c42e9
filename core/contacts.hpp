#pragma once
// Walks the interactions of an engine's last force evaluation, one record per channel that carries
// a force or overlaps: who (stable ids; planes as -(k+1)), the overlap, the unit normal and the
// force on side a. Output, stress measurement and force networks read the engine through this one
// place.
#include "core/pair_stage.hpp"
#include <cmath>
#include <stdexcept>

namespace dem {

template <class T>
struct InteractionRecord {
  std::int64_t a_id, b_id; // b_id < 0: plane -(b_id+1)
  std::size_t a, b;        // storage index of side a; of side b (or the plane index)
  bool plane;
  int channel;
  T overlap;     // -gap (m)
  Vec3<T> n;     // unit normal from b to a
  Vec3<T> force; // on a (N)
  T normal_force() const { return dot(force, n); }
  T tangential_force() const {
    return std::sqrt(std::max(norm2(force - normal_force() * n), T(0)));
  }
};

template <class Engine, class F>
void for_each_interaction(const Engine& e, F&& visit) {
  using T = typename Engine::real;
  const auto& p = e.particles;
  auto emit = [&](const auto& list, const auto& forces, bool plane) {
    // No entries (nothing to visit, so no channel forces to need: an empty list is never refused),
    // or no force evaluation since the last rebuild.
    if (list.size() == 0 || forces.size() != list.size()) return;
    if (!forces.channels_known())
      throw std::logic_error("for_each_interaction: the last force evaluation kept no channel "
                             "forces (Engine::keep_channel_forces(false))");
    for (std::size_t q = 0; q < list.size(); ++q) {
      const auto a = std::size_t(list.a[q]), b = std::size_t(list.b[q]);
      Vec3<T> n;
      T overlap;
      if (plane) {
        const auto& w = e.planes[b];
        n = {w.normal[0], w.normal[1], w.normal[2]};
        overlap = p.radius[a] - ((p.x[a] - w.point[0]) * n.x + (p.y[a] - w.point[1]) * n.y +
                                 (p.z[a] - w.point[2]) * n.z);
      } else {
        const Vec3<T> r{e.box.minimum_image(p.x[a] - p.x[b], 0),
                        e.box.minimum_image(p.y[a] - p.y[b], 1),
                        e.box.minimum_image(p.z[a] - p.z[b], 2)};
        const T d = std::sqrt(norm2(r));
        n = (T(1) / d) * r;
        overlap = p.radius[a] + p.radius[b] - d;
      }
      for (int c = 0; c < Engine::channels; ++c) {
        const Vec3<T> f = forces.force(c, q);
        // Overlapping pairs are reported even when the clipped force is zero (a contact unloading
        // faster than it relaxes): a contact is geometric.
        if (f.x == 0 && f.y == 0 && f.z == 0 && !(overlap > 0)) continue;
        visit(InteractionRecord<T>{p.id[a], plane ? -std::int64_t(b) - 1 : p.id[b], a, b, plane, c,
                                   overlap, n, f});
      }
    }
  };
  emit(e.neighbors.pairs, e.pair_forces, false);
  for (std::size_t s = 0; s < e.neighbors.far_pairs.size() && s < e.far_forces.size(); ++s)
    emit(e.neighbors.far_pairs[s], e.far_forces[s], false); // the far field's held forces (Engine)
  emit(e.neighbors.planes, e.plane_forces, true);
}

} // namespace dem
