#pragma once
// Linear spring-dashpot with a Coulomb-capped tangential spring: a test model for the engine
// (constant contact time, exact harmonic solution), not one of the paper's models.
#include "core/model.hpp"

namespace dem {

template <std::floating_point T>
struct LinearSpring {
  using real = T;
  static constexpr int channels = 1;
  static constexpr std::array<std::string_view, 1> channel_names{"contact"};
  static constexpr bool has_history = true;
  static constexpr bool needs_rotation = true;

  T k_n = 1e3;      // N/m
  T gamma_n = 0;    // N s/m, normal dashpot
  T k_t = 0;        // N/m, tangential spring
  T friction = 0.5; // Coulomb coefficient

  T max_gap() const { return 0; }
  int material_count() const { return 1; }

  template <class B>
  void evaluate(const PairKinematics<B>& k, Vec3<B>& xi, ChannelForce<B>* out) const {
    const auto touching = k.gap < B(0);
    const B fn = simd::max(B(-k_n) * k.gap - B(gamma_n) * k.v_n, B(0));
    // Spring kept in the current tangent plane, then stretched by the tangential motion.
    xi = xi - dot(xi, k.n) * k.n + k.dt * k.v_t;
    Vec3<B> ft = B(-k_t) * xi;
    const B ft2 = norm2(ft), cap = B(friction) * fn;
    const auto slide = ft2 > cap * cap;
    const B scale = simd::select(slide, cap / simd::sqrt(simd::select(slide, ft2, B(1))), B(1));
    ft = scale * ft;
    xi = scale * xi;
    out[0].normal = simd::select(touching, fn, B(0));
    out[0].tangential = select(touching, ft, Vec3<B>::zero());
    xi = select(touching, xi, Vec3<B>::zero());
  }
};

} // namespace dem
