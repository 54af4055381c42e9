#pragma once
// The shear cell's keys: one table gives each key's name, unit, default, allowed range and
// meaning; reading a case is the defaults, then the case file, then each --set, every value
// checked against its range. (Also read by the case-file fuzz target in tests/.)
#include "case_input.hpp"

#include <cmath>
#include <fmt/ranges.h>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <toml++/toml.h>
#include <vector>

namespace dem::shear {

struct Key {
  std::string name, unit;
  double fallback, lo, hi; // allowed: lo <= value <= hi (lo_open: lo < value)
  bool lo_open;
  std::string doc;
  // Values by name, each standing for a number outside [lo, hi] that only the name can give
  // (far_field_gap = "gap_min": a gap the case's other keys set); echoed by name.
  std::vector<std::pair<std::string, double>> named = {};
};
inline const double inf = std::numeric_limits<double>::infinity();
// The range of a key, as --keys and the error for a value out of it state it: "lo <= key <= hi
// unit", and any values by name.
inline std::string range_text(const Key& k) {
  std::vector<std::string> names;
  for (const auto& named : k.named)
    names.push_back(fmt::format("\"{}\"", named.first));
  return fmt::format("{} {} {} <= {}{}{}", k.lo, k.lo_open ? "<" : "<=", k.name, k.hi,
                     k.unit.empty() ? "" : " " + k.unit,
                     names.empty() ? "" : fmt::format(", or {}", fmt::join(names, ", ")));
}
// far_field_shells' largest value (shear_cell asserts it is NeighborList::max_far_shells).
inline constexpr int max_far_field_shells = 8;
// far_field_gap's name for the case's gap_min, and the value it stands for (below the key's
// range; shear_cell's far_gap_of resolves it).
inline constexpr double far_gap_is_gap_min = -1;
inline const std::vector<std::pair<std::string, double>> gap_min_by_name = {
    {"gap_min", far_gap_is_gap_min}};
inline const std::vector<Key> numeric_keys = {
    {"particles", "", 6400, 10, 1e7, false, "number of free spheres N"},
    {"normal_stress", "Pa", 200, 0, inf, true, "sigma imposed on the bottom wall"},
    {"wall_speed", "m/s", 0.5, 0, inf, false, "u_h, x-velocity of the top wall"},
    {"wall_speed_ramp", "", 0, 0, 1e3, false,
     "strain over which the top wall ramps linearly up to u_h (0 = at once)"},
    {"viscosity", "Pa s", 1e-3, 0, inf, false, "eta of the interstitial fluid (lubricated model)"},
    {"compression_viscosity", "Pa s", 0, 0, inf, false,
     "eta while the cell is compressed (preparation only); 0 = viscosity. At eta ~ 10 Pa s the "
     "film drainage makes compression creep; a smaller eta prepares the packing faster"},
    {"shear_strain", "", 5, 0, 1e6, true, "total strain u_h t / h to shear (the run's length)"},
    {"seed", "", 1, 0, 4e9, false, "random seed of sizes and positions"},
    {"dt", "s", 0, 0, inf, false,
     "time step; 0 = min(dt_fraction t_c, half the lubrication limit)"},
    {"dt_fraction", "", 0.02, 0, 0.2, true, "default dt as a fraction of the Hertz contact time"},
    {"diameter_min", "m", 1.0e-3, 0, inf, true, "smallest diameter (uniform distribution)"},
    {"diameter_max", "m", 1.5e-3, 0, inf, true, "largest diameter"},
    {"density", "kg/m^3", 2650, 0, inf, true, "rho_p"},
    {"youngs_modulus", "Pa", 1e7, 0, inf, true, "E (PHYSICS.md choice: soft, sigma/E* << 1)"},
    {"poisson_ratio", "", 0.3, -1, 0.4999, true, "nu"},
    {"restitution", "", 0.8, 0, 1, true, "normal coefficient of restitution e"},
    {"friction", "", 0.5, 0, inf, false, "interparticle Coulomb friction mu_p"},
    {"length_y", "m", 0.03, 0, inf, true, "L_y (paper: 30 mm)"},
    {"height", "m", 0.0583, 0, inf, true, "nominal wall gap h used to size L_x (paper: 58.3 mm)"},
    {"fill_fraction", "", 0.58, 0.05, 0.74, false,
     "solid fraction at which N fills L_x L_y height"},
    {"length_x", "m", 0, 0, inf, false, "L_x; 0 = sized from fill_fraction"},
    {"gap_min", "m", 0, 0, inf, false, "delta_g,min; 0 = <d>/10"},
    {"gap_max", "m", 0, 0, inf, false, "delta_g,max; 0 = <d>"},
    {"coating_volume", "m^3", inf, 0, inf, true,
     "V of the liquid bridge; inf = fully flooded (G_f = 1)"},
    {"wall_layer_thickness", "", 1.0, 0.2, 5, false, "band of glued-particle centres, in d_max"},
    {"wall_mass", "kg", 0, 0, inf, false, "mass of the loaded wall; 0 = the mass of its particles"},
    {"compression_speed", "m/s", 0, 0, inf, false,
     "terminal speed of the loaded wall (its damper sigma A / v, kept in shear: zero mean force in "
     "steady state)"},
    {"alpha", "", 0.03, 0, inf, false, "alpha in I_s = I_v + alpha I_c^2"},
    {"sample_strain", "", 0.02, 0, inf, true, "strain between measurement samples"},
    {"transient_strain", "", 1.0, 0, inf, false, "strain at the start that is never averaged"},
    {"snapshot_strain", "", 1.0, 0, inf, true, "strain between VTU snapshots"},
    {"checkpoint_strain", "", 0.5, 0, inf, true, "strain between checkpoints (DIR/checkpoint.bin)"},
    {"skin", "m", 0, 0, inf, false, "pair-list skin; 0 = 0.2 <d>"},
    {"prune_margin_of_skin", "", 0.25, 0, 1, false,
     "pruned pair list: reach past the model's range, as a fraction of the skin; 0 or 1 = none"},
    {"far_field_every", "", 0, 0, 1e6, false,
     "multiple time stepping: lubrication at gaps beyond far_field_gap is evaluated every K steps "
     "and held in between (an integer; 1 = every step; explicit integrator only; 0 = auto: the "
     "largest K <= 8 with K dt within half the explicit lubrication limit at the far gap, or at "
     "gap_min for a far gap below it; wider shells longer: far_field_shells)"},
    {"far_field_gap", "m", 0, 0, inf, false,
     "where the far field starts: a gap below gap_max (0 = contact: every pair not touching), or "
     "\"gap_min\"",
     gap_min_by_name},
    {"far_field_shells", "", 4, 1, max_far_field_shells, false,
     "the far field in up to this many shells (an integer): shell 0 beyond far_field_gap, shell "
     "s >= 1 beyond 2^s max(far_field_gap, gap_min) up to gap_max, held for far_field_every's K "
     "times its explicit lubrication limit over shell 0's (each at the same fraction of its own "
     "limit; auto also within half its own); a shell held no longer than the one inside joins "
     "it; 1 = one shell"},
    {"gravity", "m/s^2", 0, 0, 1e3, false, "gravity along -z on the free particles (paper: none)"},
    {"implicit_tolerance", "", 0, 0, 0.1, false,
     "lubrication_integrator = implicit: relative residual at which each solve stops; 0 = 1e-6 "
     "(double) or 1e-4 (float)"},
    {"max_overlap", "", 0.1, 0, 1, true,
     "watchdog: largest overlap allowed, as a fraction of the smaller radius"},
};
inline const std::map<std::string, std::vector<std::string>> text_keys = {
    {"model", {"dry", "lubricated"}},
    {"precision", {"double", "float"}},
    {"lubrication_tangential", {"true", "false"}},
    {"lubrication_integrator", {"explicit", "implicit"}},
    {"plots", {"true", "false"}},
    {"force_dt", {"true", "false"}},
    {"attractive_damping", {"false", "true"}},
};
inline const std::map<std::string, std::string> text_defaults = {
    {"model", "dry"},
    {"precision", "double"},
    {"lubrication_tangential", "true"},
    {"lubrication_integrator", "explicit"},
    {"plots", "true"},
    {"force_dt", "false"},
    {"attractive_damping", "false"}};

struct Params {
  std::map<std::string, double> num;
  std::map<std::string, std::string> text;
  double operator[](const std::string& k) const { return num.at(k); }
  // A text key whose allowed values are "true" and "false" (text_keys).
  bool flag(const std::string& k) const { return text.at(k) == "true"; }
  nlohmann::json to_json() const;
};

// The key of that name in numeric_keys, or nullptr.
inline const Key* numeric_key(const std::string& name) {
  const auto it = std::find_if(numeric_keys.begin(), numeric_keys.end(),
                               [&](const Key& k) { return k.name == name; });
  return it == numeric_keys.end() ? nullptr : &*it;
}

inline nlohmann::json Params::to_json() const {
  nlohmann::json j;
  for (const auto& [k, v] : num) {
    j[k] = std::isinf(v) ? nlohmann::json("inf") : nlohmann::json(v);
    if (const Key* key = numeric_key(k))
      for (const auto& [name, value] : key->named)
        if (v == value) j[k] = name;
  }
  for (const auto& [k, v] : text)
    j[k] = v;
  return j;
}

inline void set_value(Params& p, const std::string& key, const std::string& value,
                      const std::string& where) {
  if (text_keys.count(key)) {
    const auto& allowed = text_keys.at(key);
    if (std::find(allowed.begin(), allowed.end(), value) == allowed.end())
      throw InputError(fmt::format("{}: {} = \"{}\" is not allowed; allowed: {}", where, key, value,
                                   fmt::join(allowed, ", ")));
    p.text[key] = value;
    return;
  }
  const Key* it = numeric_key(key);
  if (!it) {
    std::vector<std::string> names;
    for (const auto& k : numeric_keys)
      names.push_back(k.name);
    for (const auto& [k, v] : text_keys)
      names.push_back(k);
    throw InputError(
        fmt::format("{}: unknown key '{}'; allowed: {}", where, key, fmt::join(names, ", ")));
  }
  std::vector<std::string> names;
  for (const auto& [name, number] : it->named) {
    if (value == name) {
      p.num[key] = number;
      return;
    }
    names.push_back(fmt::format("\"{}\"", name));
  }
  const std::string kinds = names.empty() ? fmt::format("is not a number ({})", it->unit)
                                          : fmt::format("is neither a number ({}) nor {}", it->unit,
                                                        fmt::join(names, " nor "));
  double v;
  try {
    std::size_t used = 0;
    v = (value == "inf") ? inf : std::stod(value, &used);
    if (value != "inf" && used != value.size()) throw std::invalid_argument(value);
  } catch (const std::exception&) {
    throw InputError(fmt::format("{}: {} = '{}' {}", where, key, value, kinds));
  }
  const bool ok = (it->lo_open ? v > it->lo : v >= it->lo) && v <= it->hi;
  if (!ok || std::isnan(v))
    throw InputError(
        fmt::format("{}: {} = {} is not allowed; allowed: {}", where, key, v, range_text(*it)));
  if ((key == "particles" || key == "seed") && v != std::floor(v))
    throw InputError(fmt::format("{}: {} = {} must be a whole number", where, key, v));
  p.num[key] = v;
}

// Every key at its default.
inline Params default_params() {
  Params p;
  for (const auto& k : numeric_keys)
    p.num[k.name] = k.fallback;
  p.text = text_defaults;
  return p;
}

// The keys of a flat case table (a case file) over p; WHERE names the source in messages.
inline void apply_table(Params& p, const toml::table& root, const std::string& where) {
  for (const auto& [k, node] : root) {
    const std::string key(k.str());
    std::string value;
    if (node.is_string())
      value = *node.value<std::string>();
    else if (node.is_boolean())
      value = *node.value<bool>() ? "true" : "false";
    else if (node.is_number())
      value = fmt::format("{:.17g}", *node.value<double>());
    else
      throw InputError(fmt::format("{}: key '{}' must be a number or a string", where, key));
    set_value(p, key, value, where);
  }
}

// The defaults that depend on other keys, and the checks across keys.
// The strains of a run: it must shear past the transient that is never averaged, or it has
// nothing to average (a `--from` run checks its own strains too).
inline void check_strains(const Params& p) {
  if (!(p["shear_strain"] > p["transient_strain"]))
    throw InputError(fmt::format("shear_strain = {} does not reach past transient_strain = {} "
                                 "(never averaged); allowed: shear_strain > transient_strain "
                                 "(transient_strain = 0 averages from the start)",
                                 p["shear_strain"], p["transient_strain"]));
}

inline void complete(Params& p) {
  // Compressing faster than the inertial speed sqrt(sigma/rho) would fling a loosely loaded
  // packing.
  if (p["compression_speed"] == 0)
    p.num["compression_speed"] = std::min(0.2, std::sqrt(p["normal_stress"] / p["density"]));
  if (!(p["diameter_max"] >= p["diameter_min"]))
    throw InputError(fmt::format(
        "diameter_max = {} m is below diameter_min = {} m; allowed: diameter_max >= diameter_min",
        p["diameter_max"], p["diameter_min"]));
  check_strains(p);
}

// A case: the defaults, then the case file (if any), then each --set key=value.
inline Params read_params(const std::string& file, const std::vector<std::string>& sets) {
  Params p = default_params();
  if (!file.empty()) apply_table(p, input::parse_file(file), file);
  for (const auto& s : sets) {
    const auto eq = s.find('=');
    if (eq == std::string::npos) throw InputError(fmt::format("--set {}: expected key=value", s));
    set_value(p, s.substr(0, eq), s.substr(eq + 1), "--set");
  }
  complete(p);
  return p;
}

} // namespace dem::shear
