#pragma once
// Materials and the rule for mixing two of them into the coefficients of a contact, with an
// explicit override per pair of materials. Planes use materials from the same table.
#include "core/error.hpp"
#include "models/restitution.hpp"
#include <cmath>
#include <optional>
#include <string>
#include <vector>

namespace dem {

struct Material {
  std::string name = "default";
  double youngs_modulus = 1e7; // Pa; inf = rigid (a plane)
  double poisson_ratio = 0.3;
  double density = 2650;    // kg/m^3
  double restitution = 0.8; // normal coefficient of restitution, (0, 1]
  double friction = 0.5;    // Coulomb coefficient mu_p >= 0
  // Whether the normal dashpot may pull near the end of a contact (the total normal force turns
  // negative), as in LAMMPS' `damping tsuji` without `limit_damping`; false: the force is clipped
  // at zero (a contact never pulls). Either way alpha(e) is solved for the model in use.
  bool attractive_damping = false;
};

struct PairOverride {
  int a = 0, b = 0;
  std::optional<double> restitution, friction;
  std::optional<bool> attractive_damping;
};

inline void validate(const Material& m) {
  const std::string k = "material '" + m.name + "' ";
  if (!(m.youngs_modulus > 0))
    reject(k + "youngs_modulus", m.youngs_modulus, "> 0 Pa (inf = rigid)");
  if (!(m.poisson_ratio > -1 && m.poisson_ratio < 0.5))
    reject(k + "poisson_ratio", m.poisson_ratio, "-1 < nu < 0.5");
  if (!(m.density > 0) || !std::isfinite(m.density))
    reject(k + "density", m.density, "finite > 0 kg/m^3");
  if (!(m.restitution > 0 && m.restitution <= 1))
    reject(k + "restitution", m.restitution, "0 < e <= 1");
  if (!(m.friction >= 0) || !std::isfinite(m.friction))
    reject(k + "friction", m.friction, "finite >= 0");
}

// Coefficients of one material pair (PHYSICS.md, Hertz-Mindlin).
struct ContactCoefficients {
  double e_star; // 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j  (Pa)
  double g_star; // 1/G* = 2(2-nu_i)(1+nu_i)/E_i + 2(2-nu_j)(1+nu_j)/E_j  (Pa)
  double restitution, friction, alpha;
  bool attractive_damping;
};

// Mixing: moduli by the Hertz/Mindlin series rule; restitution and friction by the geometric mean
// (equal materials keep their own values); the damping pulls only if both materials let it; an
// override replaces any of the three.
inline ContactCoefficients mix(const Material& i, const Material& j, const PairOverride* o) {
  auto compliance = [](const Material& m) {
    return (1 - m.poisson_ratio * m.poisson_ratio) / m.youngs_modulus;
  };
  auto shear_compliance = [](const Material& m) {
    return 2 * (2 - m.poisson_ratio) * (1 + m.poisson_ratio) / m.youngs_modulus;
  };
  ContactCoefficients c{};
  c.e_star = 1 / (compliance(i) + compliance(j));
  c.g_star = 1 / (shear_compliance(i) + shear_compliance(j));
  if (!std::isfinite(c.e_star))
    throw InputError("materials '" + i.name + "' and '" + j.name +
                     "' are both rigid (youngs_modulus = inf); allowed: at most one rigid side");
  c.restitution = std::sqrt(i.restitution * j.restitution);
  c.friction = std::sqrt(i.friction * j.friction);
  if (o && o->restitution) c.restitution = *o->restitution;
  if (o && o->friction) c.friction = *o->friction;
  c.attractive_damping = i.attractive_damping && j.attractive_damping;
  if (o && o->attractive_damping) c.attractive_damping = *o->attractive_damping;
  c.alpha = tsuji_alpha(c.restitution, !c.attractive_damping);
  return c;
}

// The symmetric n x n table of mixed coefficients, indexed a * n + b like the pair types.
inline std::vector<ContactCoefficients> mix_table(const std::vector<Material>& mats,
                                                  const std::vector<PairOverride>& overrides) {
  const std::size_t n = mats.size();
  for (const auto& m : mats)
    validate(m);
  for (const auto& o : overrides) {
    if (o.restitution && !(*o.restitution > 0 && *o.restitution <= 1))
      reject("pair restitution", *o.restitution, "0 < e <= 1");
    if (o.friction && !(*o.friction >= 0)) reject("pair friction", *o.friction, ">= 0");
  }
  std::vector<ContactCoefficients> t(n * n);
  for (std::size_t a = 0; a < n; ++a)
    for (std::size_t b = 0; b < n; ++b) {
      const PairOverride* o = nullptr;
      for (const auto& ov : overrides)
        if ((std::size_t(ov.a) == a && std::size_t(ov.b) == b) ||
            (std::size_t(ov.a) == b && std::size_t(ov.b) == a))
          o = &ov;
      t[a * n + b] = b < a ? t[b * n + a] : mix(mats[a], mats[b], o);
    }
  return t;
}

} // namespace dem
