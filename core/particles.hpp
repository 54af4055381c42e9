#pragma once
// Particle storage as a structure of arrays. Every per-particle field is listed once, in
// for_each_field, so resizing, re-ordering by cell and checkpointing follow from that list.
#include "core/error.hpp"
#include "core/simd.hpp"
#include <cmath>
#include <cstdint>
#include <numbers>
#include <omp.h>
#include <span>
#include <vector>

namespace dem {

inline constexpr int free_body = -1; // body index of a particle that integrates on its own

template <std::floating_point T>
struct Particles {
  using real = T;
  using index = index_t<T>;

  std::vector<std::int64_t> id;          // stable id: survives every re-ordering
  std::vector<T> x, y, z;                // position (m)
  std::vector<T> vx, vy, vz;             // velocity (m/s)
  std::vector<T> wx, wy, wz;             // angular velocity (rad/s)
  std::vector<T> fx, fy, fz;             // force (N), summed each step
  std::vector<T> tx, ty, tz;             // torque (N m)
  std::vector<T> radius, mass, inv_mass; // m, kg, 1/kg
  std::vector<T> inv_inertia;            // 1/(kg m^2); solid sphere I = 2/5 m R^2
  std::vector<index> material;           // index into the model's material table
  std::vector<index> body;               // free_body, or the rigid wall body it is glued to

  template <class F>
  void for_each_field(F&& f) {
    f(id);
    for (auto* v : {&x, &y, &z, &vx, &vy, &vz, &wx, &wy, &wz, &fx, &fy, &fz, &tx, &ty, &tz, &radius,
                    &mass, &inv_mass, &inv_inertia})
      f(*v);
    f(material);
    f(body);
  }

  std::size_t size() const { return id.size(); }

  // Appends a sphere of the given density; returns its storage index.
  std::size_t add(T px, T py, T pz, T r, T density, index mat = 0, index body_of = free_body) {
    const std::size_t k = size();
    for_each_field([](auto& v) { v.emplace_back(); });
    id[k] = static_cast<std::int64_t>(k);
    x[k] = px, y[k] = py, z[k] = pz;
    radius[k] = r;
    const T m = density * T(4) / T(3) * std::numbers::pi_v<T> * r * r * r;
    mass[k] = m;
    inv_mass[k] = T(1) / m;
    inv_inertia[k] = T(1) / (T(0.4) * m * r * r);
    material[k] = mat;
    body[k] = body_of;
    return k;
  }

  // Re-orders every field: new slot k receives old slot order[k]. On all threads (serial, it had
  // the second thread of a rebuild wait: BENCHMARKS.md session 15); the fields are independent,
  // so thread t of nt re-orders fields t, t + nt, ..., each holding one field's copy at a time.
  void permute(std::span<const index> order) {
#pragma omp parallel
    {
      const int t = omp_get_thread_num(), nt = omp_get_num_threads();
      int field = 0;
      for_each_field([&](auto& v) {
        if (field++ % nt != t) return;
        auto old = v;
        for (std::size_t k = 0; k < order.size(); ++k)
          v[k] = old[static_cast<std::size_t>(order[k])];
      });
    }
  }
};

} // namespace dem
