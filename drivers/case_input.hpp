#pragma once
// Reading case files (TOML, through toml++) strictly: every key is known, typed and range-checked,
// and a misspelled key is an error that lists the allowed ones. Shared by the case binaries.
#include "core/error.hpp"
#include "core/far_shell.hpp"
#include "core/implicit_damping.hpp"
#include "models/compose.hpp"
#include <array>
#include <cmath>
#include <fmt/ranges.h>
#include <string>
#include <toml++/toml.h>
#include <vector>

namespace dem::input {

inline void check_keys(const toml::table& t, const std::string& where,
                       const std::vector<std::string>& allowed) {
  for (const auto& [k, v] : t) {
    const std::string key(k.str());
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end())
      throw InputError(
          fmt::format("unknown key '{}' in {}; allowed: {}", key, where, fmt::join(allowed, ", ")));
  }
}

inline double number(const toml::table& t, const std::string& where, const std::string& key,
                     std::optional<double> fallback = std::nullopt) {
  const auto* node = t.get(key);
  if (!node) {
    if (fallback) return *fallback;
    throw InputError(fmt::format("missing key '{}' in {}", key, where));
  }
  if (auto v = node->value<double>()) return *v; // integers convert too
  if (auto s = node->value<std::string>(); s && (*s == "inf" || *s == "infinity"))
    return std::numeric_limits<double>::infinity();
  throw InputError(fmt::format("{}.{} must be a number", where, key));
}

inline std::string text(const toml::table& t, const std::string& where, const std::string& key,
                        std::optional<std::string> fallback = std::nullopt) {
  const auto* node = t.get(key);
  if (!node) {
    if (fallback) return *fallback;
    throw InputError(fmt::format("missing key '{}' in {}", key, where));
  }
  if (auto v = node->value<std::string>()) return *v;
  throw InputError(fmt::format("{}.{} must be a string", where, key));
}

// is_boolean: value<bool>() would also take an integer (1, 7) as true.
inline bool flag(const toml::table& t, const std::string& where, const std::string& key,
                 bool fallback) {
  const auto* node = t.get(key);
  if (!node) return fallback;
  if (!node->is_boolean()) throw InputError(fmt::format("{}.{} must be true or false", where, key));
  return *node->value<bool>();
}

inline std::array<double, 3> vec3(const toml::table& t, const std::string& where,
                                  const std::string& key,
                                  std::optional<std::array<double, 3>> fallback = std::nullopt) {
  const auto* node = t.get(key);
  if (!node) {
    if (fallback) return *fallback;
    throw InputError(fmt::format("missing key '{}' in {}", key, where));
  }
  const auto* arr = node->as_array();
  std::array<double, 3> out{};
  if (!arr || arr->size() != 3)
    throw InputError(fmt::format("{}.{} must be an array of 3 numbers (SI units)", where, key));
  for (std::size_t k = 0; k < 3; ++k) {
    auto v = (*arr)[k].value<double>();
    if (!v) throw InputError(fmt::format("{}.{}[{}] must be a number", where, key, k));
    out[k] = *v;
  }
  return out;
}

inline const toml::array* array_of_tables(const toml::table& t, const std::string& key) {
  const auto* node = t.get(key);
  if (!node) return nullptr;
  const auto* arr = node->as_array();
  if (!arr || !arr->is_array_of_tables())
    throw InputError(fmt::format("'{}' must be written as [[{}]] tables", key, key));
  return arr;
}

// [[material]] name, youngs_modulus (Pa), poisson_ratio, density (kg/m^3), restitution, friction,
// attractive_damping.
inline std::vector<Material> materials(const toml::table& root) {
  std::vector<Material> out;
  if (const auto* arr = array_of_tables(root, "material"))
    for (std::size_t k = 0; k < arr->size(); ++k) {
      const auto& t = *(*arr)[k].as_table();
      const std::string where = fmt::format("[[material]] #{}", k + 1);
      check_keys(t, where,
                 {"name", "youngs_modulus", "poisson_ratio", "density", "restitution", "friction",
                  "attractive_damping"});
      Material m;
      m.name = text(t, where, "name");
      m.youngs_modulus = number(t, where, "youngs_modulus", m.youngs_modulus);
      m.poisson_ratio = number(t, where, "poisson_ratio", m.poisson_ratio);
      m.density = number(t, where, "density", m.density);
      m.restitution = number(t, where, "restitution", m.restitution);
      m.friction = number(t, where, "friction", m.friction);
      m.attractive_damping = flag(t, where, "attractive_damping", m.attractive_damping);
      validate(m);
      out.push_back(m);
    }
  if (out.empty()) out.push_back(Material{});
  return out;
}

inline int material_index(const std::vector<Material>& mats, const std::string& name,
                          const std::string& where) {
  for (std::size_t k = 0; k < mats.size(); ++k)
    if (mats[k].name == name) return int(k);
  std::vector<std::string> names;
  for (const auto& m : mats)
    names.push_back(m.name);
  throw InputError(fmt::format("{}: material = '{}' is not defined; allowed: {}", where, name,
                               fmt::join(names, ", ")));
}

// [[pair]] materials = [a, b], restitution, friction, attractive_damping (overrides of the mixing
// rule).
inline std::vector<PairOverride> pair_overrides(const toml::table& root,
                                                const std::vector<Material>& mats) {
  std::vector<PairOverride> out;
  if (const auto* arr = array_of_tables(root, "pair"))
    for (std::size_t k = 0; k < arr->size(); ++k) {
      const auto& t = *(*arr)[k].as_table();
      const std::string where = fmt::format("[[pair]] #{}", k + 1);
      check_keys(t, where, {"materials", "restitution", "friction", "attractive_damping"});
      const auto* names = t.get("materials") ? t.get("materials")->as_array() : nullptr;
      if (!names || names->size() != 2 || !(*names)[0].is_string() || !(*names)[1].is_string())
        throw InputError(where +
                         ": materials must be two material names, e.g. [\"glass\", \"steel\"]");
      PairOverride o;
      o.a = material_index(mats, *(*names)[0].value<std::string>(), where);
      o.b = material_index(mats, *(*names)[1].value<std::string>(), where);
      if (t.get("restitution")) o.restitution = number(t, where, "restitution");
      if (t.get("friction")) o.friction = number(t, where, "friction");
      if (t.get("attractive_damping"))
        o.attractive_damping = flag(t, where, "attractive_damping", false);
      out.push_back(o);
    }
  return out;
}

// [lubrication] viscosity (Pa s), gap_min, gap_max (m), coating_volume (m^3 or "inf"),
// tangential (bool).
template <std::floating_point T>
PitoisLubrication<T> lubrication(const toml::table& t, const std::string& where) {
  // `integrator`, `far_every` and `far_gap` are the engine's (collide reads them:
  // lubrication_integrator, far_field).
  check_keys(t, where,
             {"viscosity", "gap_min", "gap_max", "coating_volume", "tangential", "integrator",
              "far_every", "far_gap"});
  PitoisLubrication<T> lub;
  lub.viscosity = T(number(t, where, "viscosity"));
  lub.gap_min = T(number(t, where, "gap_min", double(lub.gap_min)));
  lub.gap_max = T(number(t, where, "gap_max", double(lub.gap_max)));
  lub.coating_volume =
      T(number(t, where, "coating_volume", std::numeric_limits<double>::infinity()));
  lub.tangential = flag(t, where, "tangential", lub.tangential != T(0)) ? T(1) : T(0);
  lub.validate();
  return lub;
}

// How the lubrication force is integrated: "explicit" (velocity Verlet, the default) or
// "implicit" (backward Euler, core/implicit_damping.hpp), as shear_cell's lubrication_integrator.
inline DampingScheme lubrication_integrator(const toml::table& t, const std::string& where) {
  const std::string s = text(t, where, "integrator", "explicit");
  if (s == "explicit") return DampingScheme::explicit_verlet;
  if (s == "implicit") return DampingScheme::backward_euler;
  reject(where + " integrator", "\"" + s + "\"", "\"explicit\" or \"implicit\"");
}

// The far field (Engine::far_field), one shell: far_every (an integer >= 1, default 1: none) and
// far_gap (m, default 0: every pair not in contact, as shear_cell's far_field_gap), below the
// lubrication's range gap_max (m); the engine checks the rest at setup.
template <std::floating_point T>
std::vector<FarShell<T>> far_field(const toml::table& t, const std::string& where, double gap_max) {
  const double every = number(t, where, "far_every", 1.0);
  if (!(every >= 1) || every != std::floor(every) || every > 1e6)
    reject(where + " far_every", every, "an integer, 1 (no far field) to 1e6");
  const double gap = number(t, where, "far_gap", 0.0);
  if (every == 1) return {};
  if (!(gap >= 0 && gap < gap_max))
    throw InputError(fmt::format("{} far_gap = {} m; allowed: 0 <= far_gap < gap_max = {} m "
                                 "(far_every = {})",
                                 where, gap, gap_max, every));
  return {{T(gap), int(every)}};
}

// A case's words for the far field's refusals (Engine::far_field_block): `hold`, the setting that
// asked for a far field ("far_field_every = 4"); `off`, the values that ask for none; `wet`, what
// a model with lubrication takes; the keys of the lubrication integrator and the prune margin.
struct FarFieldKeys {
  std::string hold, off, wet, integrator, margin;
};
// Throws where the engine `e` cannot run its far field, naming the case's keys (the engine's own
// refusals at setup name its fields).
template <class E>
void refuse_far_field(const E& e, const FarFieldKeys& k) {
  switch (e.far_field_block()) {
  case FarFieldBlock::none:
    return;
  case FarFieldBlock::contact_only:
    throw InputError(fmt::format(
        "{}: the model is dry (no lubrication to hold); allowed: {}, or {}", k.hold, k.off, k.wet));
  case FarFieldBlock::implicit:
    throw InputError(fmt::format("{} with {} = implicit (the solve takes every pair's damping); "
                                 "allowed: {}, or {} = explicit",
                                 k.hold, k.integrator, k.off, k.integrator));
  case FarFieldBlock::unpruned:
    throw InputError(fmt::format("{} needs the pruned pair list (its far list); {} = {}, allowed: "
                                 "0 < {} < 1",
                                 k.hold, k.margin, double(e.prune_margin_of_skin), k.margin));
  }
}

inline toml::table parse_file(const std::string& path) {
  try {
    return toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    throw InputError(fmt::format("{}:{}:{}: {}", path, e.source().begin.line,
                                 e.source().begin.column, e.description()));
  }
}

} // namespace dem::input
