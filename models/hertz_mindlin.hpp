#pragma once
// Hertz-Mindlin contact with Tsuji damping (PHYSICS.md; Tsuji, Tanaka & Ishida 1992; Mindlin 1949):
//   normal      F_n = (4/3) E* sqrt(R*) delta^(3/2) - eta_n v_n,  eta_n = alpha(e) sqrt(m* k_n),
//               k_n = (4/3) E* sqrt(R* delta), clipped at zero (a contact never pulls) unless
//               the material pair's damping is attractive (Material::attractive_damping);
//   tangential  F_t = -k_t xi - eta_t v_t, k_t = 8 G* sqrt(R* delta), eta_t = alpha sqrt(m* k_t),
//               |F_t| <= mu_p |F_n|; on sliding xi is rescaled so that k_t |xi| = mu_p |F_n|
//               (|F_n|: a pulling contact keeps friction, as LAMMPS' Fncrit = |F_n|).
// The spring xi (per-pair history) is rotated into the current tangent plane each step, keeping
// its length. Torques follow in the pair stage from the lever arms R - delta/2.
// HertzMindlin<T, false> is the frictionless contact (mu_p = 0): the normal force alone, so the
// scene keeps no per-pair history and integrates no rotation (the pair stage skips both).
#include "core/model.hpp"
#include "models/materials.hpp"
#include <limits>
#include <vector>

namespace dem {

template <std::floating_point T, bool Frictional = true>
struct HertzMindlin {
  using real = T;
  static constexpr int channels = 1;
  static constexpr std::array<std::string_view, 1> channel_names{"contact"};
  static constexpr bool has_history = Frictional;
  static constexpr bool needs_rotation = Frictional;

  // Per material pair, indexed like the pair types (a * n + b), the factors of the force law that
  // do not depend on the overlap: k_n = kn_coef sqrt(R* delta), k_t = kt_coef sqrt(R* delta), and,
  // as eta = alpha sqrt(m* k), eta_n = eta_n_coef s, eta_t = eta_t_coef s with s = sqrt(m*
  // sqrt(R* delta)): one square root per pair for both dashpots.
  std::vector<T> kn_coef, kt_coef, eta_n_coef, eta_t_coef, friction;
  // The least normal force: 0 (clipped), or the lowest finite T where the damping may pull.
  std::vector<T> fn_floor;
  int n_materials = 1;

  HertzMindlin() : HertzMindlin(std::vector<Material>{Material{}}, {}) {}
  HertzMindlin(const std::vector<Material>& mats, const std::vector<PairOverride>& overrides)
      : n_materials(int(mats.size())) {
    for (const auto& c : mix_table(mats, overrides)) {
      kn_coef.push_back(T(4.0 / 3.0 * c.e_star)), kt_coef.push_back(T(8 * c.g_star));
      eta_n_coef.push_back(T(c.alpha * std::sqrt(4.0 / 3.0 * c.e_star)));
      eta_t_coef.push_back(T(c.alpha * std::sqrt(8 * c.g_star)));
      friction.push_back(T(c.friction));
      fn_floor.push_back(c.attractive_damping ? std::numeric_limits<T>::lowest() : T(0));
      if (!Frictional && c.friction != 0)
        throw InputError(fmt::format("friction = {} with the frictionless contact model; "
                                     "allowed: 0 (or the frictional HertzMindlin)",
                                     c.friction));
    }
  }

  T max_gap() const { return 0; }
  int material_count() const { return n_materials; }

  // A one-material scene (type 0 everywhere) reads the table once instead of gathering it.
  template <class B>
  B per_type(const std::vector<T>& table, const index_of<B>& type) const {
    return n_materials == 1 ? B(table[0]) : simd::gather<B>(table.data(), type);
  }

  template <class B>
  void evaluate(const PairKinematics<B>& k, Vec3<B>& xi, ChannelForce<B>* out) const {
    const B overlap = -k.gap;
    const auto touching = overlap > B(0);
    const B d = simd::max(overlap, B(0));
    const B sqrt_rd = simd::sqrt(k.r_eff * d);
    const B kn = per_type<B>(kn_coef, k.type) * sqrt_rd;
    const B s = simd::sqrt(k.m_eff * sqrt_rd);
    const B fn = simd::max(kn * d - per_type<B>(eta_n_coef, k.type) * s * k.v_n,
                           per_type<B>(fn_floor, k.type));
    if constexpr (!Frictional) {
      (void)xi; // the normal force alone
      out[0].normal = simd::select(touching, fn, B(0));
      out[0].tangential = Vec3<B>::zero();
      return;
    } else {
      const B kt = per_type<B>(kt_coef, k.type) * sqrt_rd;
      const B eta_t = per_type<B>(eta_t_coef, k.type) * s;
      const B mu = per_type<B>(friction, k.type);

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
      // One square root and one division serve both caps: a sliding spring is rescaled (and then
      // the force is the spring force, of length cap), otherwise the trial force is.
      const B cap = mu * simd::abs(fn), spring2 = kt * kt * norm2(xi);
      const auto slide = spring2 > cap * cap;
      const Vec3<B> trial = -(kt * xi) - eta_t * k.v_t;
      const B trial2 = norm2(trial);
      const auto over = trial2 > cap * cap;
      const auto capped = slide || over;
      const B scale = simd::select(
          capped,
          cap / simd::sqrt(simd::select(capped, simd::select(slide, spring2, trial2), B(1))), B(1));
      xi = simd::select(slide, scale, B(1)) * xi;
      const Vec3<B> ft = select(slide, -(kt * xi), simd::select(over, scale, B(1)) * trial);

      out[0].normal = simd::select(touching, fn, B(0));
      out[0].tangential = select(touching, ft, Vec3<B>::zero());
      xi = select(touching, xi, Vec3<B>::zero());
    }
  }
};

} // namespace dem
