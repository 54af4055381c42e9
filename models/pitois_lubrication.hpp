#pragma once
// Pitois lubrication (paper Eq. 4; Pitois, Moucheront & Chateau 2000; Goldman, Cox & Brenner 1967):
//   normal      F_n = -6 pi eta R*^2 G_f^2 v_n / delta
//   tangential  F_t = -6 pi eta R* v_t [(8/15) ln(R*/delta) + 0.9588]
// with delta = max(gap, gap_min) (also in contact, on top of Hertz-Mindlin) and no force beyond
// gap_max. Finite coating volume V: G_f = 1 - 1/sqrt(1 + V/(pi R* delta^2)); V = inf gives G_f = 1.
// The bracket is positive for delta < 6 R* and is held at >= 0 beyond, so a wide gap_max never
// turns the drag into a push.
#include "core/error.hpp"
#include "core/model.hpp"
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace dem {

template <std::floating_point T>
struct PitoisLubrication {
  using real = T;
  static constexpr int channels = 1;
  static constexpr std::array<std::string_view, 1> channel_names{"viscous"};
  static constexpr bool has_history = false;
  static constexpr bool needs_rotation = true;

  T viscosity = T(1e-3);                                 // eta (Pa s)
  T gap_min = T(1.25e-4);                                // delta_g,min (m), ~ <d>/10
  T gap_max = T(1.25e-3);                                // delta_g,max (m), ~ <d>
  T coating_volume = std::numeric_limits<T>::infinity(); // V (m^3) per pair; inf: G_f = 1
  T tangential = 1; // 1: with the tangential term; 0: normal lubrication only

  void validate() const {
    if (!(viscosity >= 0) || !std::isfinite(viscosity))
      reject("viscosity", viscosity, "finite >= 0 Pa s");
    if (!(gap_min > 0)) reject("gap_min", gap_min, "> 0 m");
    if (!(gap_max > gap_min) || !std::isfinite(gap_max))
      throw InputError(
          fmt::format("gap_min = {} m must be below gap_max = {} m; allowed: 0 < gap_min < gap_max",
                      gap_min, gap_max));
    if (!(coating_volume > 0)) reject("coating_volume", coating_volume, "> 0 m^3, or inf");
  }

  T max_gap() const { return gap_max; }

  // The explicit scheme's stable step 2 m*/sum(c) (PHYSICS.md, time-step limits; a force linear
  // in the velocity, taken at the half-step velocity, multiplies it by 1 - c dt/m* per step) for
  // a sphere of diameter d among `neighbours` equal ones, each at a gap `gap_m`, with this
  // model's coefficients there (damping). Two modes per pair: the normal one, rate c_n/m*, and
  // the slip of the contact point, rate c_t (1/m* + l_a^2/I_a + l_b^2/I_b) = 3.5 c_t/m* for equal
  // spheres (l = R, I = 2/5 m R^2), since the tangential force also spins both spheres. At
  // gap_min = d/8 (shear_cell's <d>/10 for its smallest spheres, d = 0.8 <d>) the slip mode binds
  // (3.5 c_t = 4.65 against c_n = 2, in units of 6 pi eta R*). Infinite without viscosity.
  double explicit_limit_s(double diameter_m, double density_kg_m3, double gap_m,
                          int neighbours = 12) const {
    PairKinematics<T> pair{};
    pair.gap = T(gap_m), pair.r_eff = T(diameter_m / 4); // R* of two equal spheres
    const Damping<T> c = damping(pair);
    const double m_star =
        density_kg_m3 * std::numbers::pi / 6 * diameter_m * diameter_m * diameter_m / 2;
    const double rate = neighbours * std::max(double(c.normal), 3.5 * double(c.tangential));
    return rate > 0 ? 2 * m_star / rate : std::numeric_limits<double>::infinity();
  }
  int material_count() const { return 1; }

  // The force is linear in the velocity: this is all of it (channel 0, "viscous").
  static constexpr int damping_channel = 0;
  template <class B>
  Damping<B> damping(const PairKinematics<B>& k) const {
    constexpr T six_pi = 6 * std::numbers::pi_v<T>;
    const auto active = k.gap < B(gap_max);
    const B delta = simd::max(k.gap, B(gap_min));
    // G_f = 1 - t with t = 1/sqrt(1 + V/(pi R* delta^2)), written as 1/((1+y)(1+t)), y = pi R*
    // delta^2/V, t = sqrt(y/(1+y)): no cancellation for small V. V = inf gives y = 0 and G_f = 1
    // exactly, without the square root and two divisions (the paper's thick coatings, the default).
    B g2 = B(1);
    if (std::isfinite(coating_volume)) {
      const B y = B(std::numbers::pi_v<T> / coating_volume) * k.r_eff * delta * delta;
      const B g = B(1) / ((B(1) + y) * (B(1) + simd::sqrt(y / (B(1) + y))));
      g2 = g * g;
    }
    const B cn = B(six_pi * viscosity) * k.r_eff * k.r_eff * g2 / delta;
    const B bracket = simd::max(B(T(8) / T(15)) * simd::log(k.r_eff / delta) + B(T(0.9588)), B(0));
    const B ct = B(six_pi * viscosity * tangential) * k.r_eff * bracket;
    return {simd::select(active, cn, B(0)), simd::select(active, ct, B(0))};
  }

  template <class B>
  void evaluate(const PairKinematics<B>& k, Vec3<B>&, ChannelForce<B>* out) const {
    const Damping<B> c = damping(k);
    // Beyond gap_max the coefficients are zero; the select keeps that force +0 (not -0 x v).
    const auto active = k.gap < B(gap_max);
    out[0].normal = simd::select(active, -c.normal * k.v_n, B(0));
    out[0].tangential = select(active, -c.tangential * k.v_t, Vec3<B>::zero());
  }
};

} // namespace dem
