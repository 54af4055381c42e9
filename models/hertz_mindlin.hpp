#pragma once
// Hertz-Mindlin contact with Tsuji damping (PHYSICS.md; Tsuji, Tanaka & Ishida 1992; Mindlin 1949):
//   normal      F_n = (4/3) E* sqrt(R*) delta^(3/2) - eta_n v_n,  eta_n = alpha(e) sqrt(m* k_n),
//               k_n = (4/3) E* sqrt(R* delta), clipped at zero (a contact never pulls);
//   tangential  F_t = -k_t xi - eta_t v_t, k_t = 8 G* sqrt(R* delta), eta_t = alpha sqrt(m* k_t),
//               |F_t| <= mu_p F_n; on sliding xi is rescaled so that k_t |xi| = mu_p F_n.
// The spring xi (per-pair history) is rotated into the current tangent plane each step, keeping
// its length. Torques follow in the pair stage from the lever arms R - delta/2.
// HertzMindlin<T, false> is the frictionless contact (mu_p = 0): the normal force alone, so the
// scene keeps no per-pair history and integrates no rotation (the pair stage skips both).
#include "core/model.hpp"
#include "models/materials.hpp"
#include <vector>

namespace dem {

template <std::floating_point T, bool Frictional = true>
struct HertzMindlin {
  using real = T;
  static constexpr int channels = 1;
  static constexpr std::array<std::string_view, 1> channel_names{"contact"};
  static constexpr bool has_history = Frictional;
  static constexpr bool needs_rotation = Frictional;

  // Per material pair, indexed like the pair types (a * n + b).
  std::vector<T> e_star, g_star, alpha, friction;
  int n_materials = 1;

  HertzMindlin() : HertzMindlin(std::vector<Material>{Material{}}, {}) {}
  HertzMindlin(const std::vector<Material>& mats, const std::vector<PairOverride>& overrides)
      : n_materials(int(mats.size())) {
    for (const auto& c : mix_table(mats, overrides)) {
      e_star.push_back(T(c.e_star)), g_star.push_back(T(c.g_star));
      alpha.push_back(T(c.alpha)), friction.push_back(T(c.friction));
      if (!Frictional && c.friction != 0)
        throw InputError(fmt::format("friction = {} with the frictionless contact model; "
                                     "allowed: 0 (or the frictional HertzMindlin)",
                                     c.friction));
    }
  }

  T max_gap() const { return 0; }
  int material_count() const { return n_materials; }

  template <class B>
  void evaluate(const PairKinematics<B>& k, Vec3<B>& xi, ChannelForce<B>* out) const {
    const B overlap = -k.gap;
    const auto touching = overlap > B(0);
    const B d = simd::max(overlap, B(0));
    const B E = simd::gather<B>(e_star.data(), k.type), G = simd::gather<B>(g_star.data(), k.type);
    const B a = simd::gather<B>(alpha.data(), k.type),
            mu = simd::gather<B>(friction.data(), k.type);
    const B sqrt_rd = simd::sqrt(k.r_eff * d);
    const B kn = B(T(4) / T(3)) * E * sqrt_rd;
    const B kt = B(8) * G * sqrt_rd;
    const B eta_n = a * simd::sqrt(k.m_eff * kn), eta_t = a * simd::sqrt(k.m_eff * kt);
    const B fn = simd::max(kn * d - eta_n * k.v_n, B(0));
    if constexpr (!Frictional) {
      (void)G, (void)mu, (void)kt, (void)eta_t, (void)xi; // the normal force alone
      out[0].normal = simd::select(touching, fn, B(0));
      out[0].tangential = Vec3<B>::zero();
      return;
    } else {

      // Rotate the old spring into the current tangent plane, keeping its length, then stretch it.
      const B len2 = norm2(xi);
      Vec3<B> xp = xi - dot(xi, k.n) * k.n;
      const B lp2 = norm2(xp);
      const auto rescale = lp2 > B(0);
      xp = simd::select(rescale, simd::sqrt(len2 / simd::select(rescale, lp2, B(1))), B(1)) * xp;
      xi = xp + k.dt * k.v_t;

      // Coulomb (PHYSICS.md): when the spring alone exceeds mu F_n the contact slides; the spring
      // is rescaled to k_t |xi| = mu F_n and the force is the capped spring force. Otherwise the
      // force is spring plus dashpot, itself capped at mu F_n. The friction force then never points
      // along the slip, however large the dashpot term is at first touch.
      const B cap = mu * fn, spring2 = kt * kt * norm2(xi);
      const auto slide = spring2 > cap * cap;
      xi = simd::select(slide, cap / simd::sqrt(simd::select(slide, spring2, B(1))), B(1)) * xi;
      Vec3<B> ft = -(kt * xi) - simd::select(slide, B(0), eta_t) * k.v_t;
      const B ft2 = norm2(ft);
      const auto over = ft2 > cap * cap;
      ft = simd::select(over, cap / simd::sqrt(simd::select(over, ft2, B(1))), B(1)) * ft;

      out[0].normal = simd::select(touching, fn, B(0));
      out[0].tangential = select(touching, ft, Vec3<B>::zero());
      xi = select(touching, xi, Vec3<B>::zero());
    }
  }
};

} // namespace dem
