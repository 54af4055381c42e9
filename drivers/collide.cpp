// collide SCENE.toml --out DIR: small validation scenes and users' own scenes of a few particles.
// Writes DIR/trajectory.csv (t,id,x,y,z,vx,vy,vz,wx,wy,wz) and DIR/contacts.csv
// (t,i,j,overlap,fn,ft,channel) every output_interval, plus the first and the last state.
#include "case_input.hpp"
#include "core/contacts.hpp"
#include "core/engine.hpp"
#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
#include <variant>

using namespace dem;
namespace fs = std::filesystem;

namespace {

struct Output {
  std::FILE* traj = nullptr;
  std::FILE* contacts = nullptr;
  ~Output() {
    if (traj) std::fclose(traj);
    if (contacts) std::fclose(contacts);
  }
};

template <class E>
void write_state(const E& e, Output& out) {
  const auto& p = e.particles;
  std::vector<std::size_t> by_id(p.size());
  for (std::size_t k = 0; k < p.size(); ++k)
    by_id[std::size_t(p.id[k])] = k;
  for (std::size_t id = 0; id < p.size(); ++id) {
    const auto k = by_id[id];
    fmt::print(out.traj,
               "{:.9g},{},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g},{:.9g}\n", e.time,
               id, p.x[k], p.y[k], p.z[k], p.vx[k], p.vy[k], p.vz[k], p.wx[k], p.wy[k], p.wz[k]);
  }
  for_each_interaction(e, [&](const auto& r) {
    const auto lo = r.plane ? r.a_id : std::min(r.a_id, r.b_id);
    const auto hi = r.plane ? r.b_id : std::max(r.a_id, r.b_id);
    fmt::print(out.contacts, "{:.9g},{},{},{:.9g},{:.9g},{:.9g},{}\n", e.time, lo, hi, r.overlap,
               r.normal_force(), r.tangential_force(),
               E::model_type::channel_names[std::size_t(r.channel)]);
  });
}

template <class T, class Model>
int simulate(const toml::table& root, Model model, const fs::path& dir) {
  using namespace dem::input;
  Engine<T, Model> e(std::move(model));
  const auto mats = materials(root);
  const auto& run = *root["run"].as_table();
  e.dt = T(number(run, "[run]", "dt"));
  const double duration = number(run, "[run]", "duration");
  const double interval = number(run, "[run]", "output_interval");
  if (!(duration > 0)) reject("[run] duration", duration, "> 0 s");
  if (!(interval > 0)) reject("[run] output_interval", interval, "> 0 s");
  e.skin = T(number(run, "[run]", "skin", -1.0));
  const auto g = vec3(run, "[run]", "gravity", std::array<double, 3>{0, 0, 0});
  e.gravity = {T(g[0]), T(g[1]), T(g[2])};

  const auto* parts = array_of_tables(root, "particle");
  if (!parts || parts->empty()) throw InputError("the scene has no [[particle]]");
  std::array<double, 3> lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  double r_max = 0;
  for (std::size_t k = 0; k < parts->size(); ++k) {
    const auto& t = *(*parts)[k].as_table();
    const std::string where = fmt::format("[[particle]] #{}", k + 1);
    check_keys(t, where, {"material", "radius", "position", "velocity", "angular_velocity"});
    const int mat = material_index(mats, text(t, where, "material", mats[0].name), where);
    const double r = number(t, where, "radius");
    if (!(r > 0)) reject(where + " radius", r, "> 0 m");
    const auto x = vec3(t, where, "position");
    const auto v = vec3(t, where, "velocity", std::array<double, 3>{0, 0, 0});
    const auto w = vec3(t, where, "angular_velocity", std::array<double, 3>{0, 0, 0});
    const auto s = e.particles.add(T(x[0]), T(x[1]), T(x[2]), T(r),
                                   T(mats[std::size_t(mat)].density), index_t<T>(mat));
    e.particles.vx[s] = T(v[0]), e.particles.vy[s] = T(v[1]), e.particles.vz[s] = T(v[2]);
    e.particles.wx[s] = T(w[0]), e.particles.wy[s] = T(w[1]), e.particles.wz[s] = T(w[2]);
    for (int a = 0; a < 3; ++a)
      lo[a] = std::min(lo[a], x[a]), hi[a] = std::max(hi[a], x[a]);
    r_max = std::max(r_max, r);
  }
  if (const auto* planes = array_of_tables(root, "plane"))
    for (std::size_t k = 0; k < planes->size(); ++k) {
      const auto& t = *(*planes)[k].as_table();
      const std::string where = fmt::format("[[plane]] #{}", k + 1);
      check_keys(t, where, {"material", "point", "normal"});
      const auto pt = vec3(t, where, "point"), nr = vec3(t, where, "normal");
      const double len = std::hypot(nr[0], nr[1], nr[2]);
      if (!(len > 0)) throw InputError(where + ": normal must be a non-zero vector");
      Plane<T> pl;
      for (int a = 0; a < 3; ++a)
        pl.point[a] = T(pt[a]), pl.normal[a] = T(nr[a] / len);
      pl.material = material_index(mats, text(t, where, "material", mats[0].name), where);
      e.planes.push_back(pl);
    }
  if (const auto* box = root["box"].as_table()) {
    check_keys(*box, "[box]", {"lower", "upper", "periodic"});
    const auto l = vec3(*box, "[box]", "lower"), u = vec3(*box, "[box]", "upper");
    for (int a = 0; a < 3; ++a) {
      if (!(u[a] > l[a]))
        throw InputError(
            fmt::format("[box] upper[{}] = {} must exceed lower[{}] = {}", a, u[a], a, l[a]));
      e.box.lower[a] = T(l[a]), e.box.upper[a] = T(u[a]);
    }
    const auto* per = box->get("periodic") ? box->get("periodic")->as_array() : nullptr;
    if (per) {
      if (per->size() != 3) throw InputError("[box] periodic must be three booleans");
      for (std::size_t a = 0; a < 3; ++a) {
        auto b = (*per)[a].value<bool>();
        if (!b) throw InputError("[box] periodic must be three booleans");
        e.box.periodic[a] = *b;
      }
    } else
      e.box.periodic = {false, false, false};
  } else {
    // No box: a closed one around the particles, wide enough for them to fly apart a little.
    const double margin = 20 * r_max;
    for (int a = 0; a < 3; ++a)
      e.box.lower[a] = T(lo[a] - margin), e.box.upper[a] = T(hi[a] + margin);
    e.box.periodic = {false, false, false};
  }

  e.setup();
  fs::create_directories(dir);
  Output out;
  out.traj = std::fopen((dir / "trajectory.csv").c_str(), "w");
  out.contacts = std::fopen((dir / "contacts.csv").c_str(), "w");
  if (!out.traj || !out.contacts) throw InputError("cannot write into --out " + dir.string());
  std::fputs("t,id,x,y,z,vx,vy,vz,wx,wy,wz\n", out.traj);
  std::fputs("t,i,j,overlap,fn,ft,channel\n", out.contacts);
  write_state(e, out);
  const auto steps = std::int64_t(std::llround(duration / double(e.dt)));
  const auto every = std::max<std::int64_t>(1, std::llround(interval / double(e.dt)));
  for (std::int64_t s = 1; s <= steps; ++s) {
    e.step();
    if (s % every == 0 || s == steps) write_state(e, out);
  }
  fmt::print("collide: {} particles, {} steps of {:.4g} s, output in {}\n", e.particles.size(),
             steps, double(e.dt), dir.string());
  return 0;
}

template <class T>
int dispatch_model(const toml::table& root, const fs::path& dir) {
  using namespace dem::input;
  const auto mats = materials(root);
  HertzMindlin<T> contact(mats, pair_overrides(root, mats));
  const auto* model = root["model"].as_table();
  const std::string kind = model ? text(*model, "[model]", "kind", "dry") : "dry";
  if (model) check_keys(*model, "[model]", {"kind"});
  if (kind == "dry") {
    if (root.get("lubrication")) throw InputError("[lubrication] given but [model] kind = \"dry\"");
    return simulate<T>(root, Dry<T>(contact), dir);
  }
  if (kind == "lubricated") {
    const auto* lub = root["lubrication"].as_table();
    if (!lub) throw InputError("[model] kind = \"lubricated\" needs a [lubrication] table");
    return simulate<T>(root, Lubricated<T>(contact, lubrication<T>(*lub, "[lubrication]")), dir);
  }
  reject("[model] kind", "\"" + kind + "\"", "\"dry\" or \"lubricated\"");
}

int run_scene(const std::string& scene, const fs::path& dir) {
  using namespace dem::input;
  const auto root = parse_file(scene);
  check_keys(root, "the scene",
             {"run", "model", "material", "pair", "particle", "plane", "box", "lubrication"});
  const auto* run = root["run"].as_table();
  if (!run) throw InputError("the scene needs a [run] table with dt, duration, output_interval");
  check_keys(*run, "[run]", {"dt", "duration", "output_interval", "precision", "skin", "gravity"});
  const std::string precision = text(*run, "[run]", "precision", "double");
  if (precision == "double") return dispatch_model<double>(root, dir);
  if (precision == "float") return dispatch_model<float>(root, dir);
  reject("[run] precision", "\"" + precision + "\"", "\"double\" or \"float\"");
}

} // namespace

int main(int argc, char** argv) {
  CLI::App app{"collide: run a small DEM scene from a TOML file"};
  std::string scene, out;
  app.add_option("scene", scene, "scene file (TOML)")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "output directory")->required();
  CLI11_PARSE(app, argc, argv);
  try {
    return run_scene(scene, out);
  } catch (const InputError& e) {
    fmt::print(stderr, "collide: error: {}\n", e.what());
    return 2;
  }
}
