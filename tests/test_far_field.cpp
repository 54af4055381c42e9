// The far field (Engine::far_field, NeighborList's far lists): pairs beyond a far gap evaluated
// every few steps, their forces held in between, in shells held the longer the wider their gaps
// (multiple time stepping).
#include "collisions.hpp"
#include "core/contacts.hpp"
#include "core/io/checkpoint.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>
#include <filesystem>
#include <map>
#include <omp.h>
#include <set>
#include <utility>

using namespace dem;

namespace {
using test::dense_lubricated;

// Scene: test::dense_start (3000 spheres placed at random between two walls, random velocities
// and spins, dt 2e-5 s) with the lubricated springs of test::dense_lubricated (range a gap of
// 0.4 mm); the far field `shells` (none: every pair at every step).
template <class T>
Engine<T, decltype(dense_lubricated<T>())> dense_scene(std::vector<FarShell<T>> shells) {
  Engine<T, decltype(dense_lubricated<T>())> e(dense_lubricated<T>());
  test::dense_start(e);
  e.far_field = std::move(shells);
  return e;
}
// One shell beyond 0.1 mm (a quarter of the range) held for 4 steps, and three: beyond contact
// for 2 steps, 0.1 mm for 4, 0.2 mm for 8.
template <class T>
const std::vector<FarShell<T>> one_shell{{T(1e-4), 4}};
template <class T>
const std::vector<FarShell<T>> three_shells{{T(0), 2}, {T(1e-4), 4}, {T(2e-4), 8}};

template <class E>
double gap_of(const E& e, std::size_t i, std::size_t j) {
  const auto& p = e.particles;
  const double dx = e.box.minimum_image(p.x[i] - p.x[j], 0),
               dy = e.box.minimum_image(p.y[i] - p.y[j], 1),
               dz = e.box.minimum_image(p.z[i] - p.z[j], 2);
  return std::sqrt(dx * dx + dy * dy + dz * dz) - double(p.radius[i]) - double(p.radius[j]);
}

template <class E>
std::multiset<std::pair<std::int64_t, std::int64_t>> id_pairs(const E& e,
                                                              const Interactions<double>& l) {
  std::multiset<std::pair<std::int64_t, std::int64_t>> s;
  for (std::size_t q = 0; q < l.size(); ++q) {
    const auto a = e.particles.id[std::size_t(l.a[q])], b = e.particles.id[std::size_t(l.b[q])];
    s.insert({std::min(a, b), std::max(a, b)});
  }
  return s;
}
} // namespace

// Claims, in the dense scene with its far field in shells (below), over 400 steps (prunes and
// rebuilds included):
// - at setup the near and far lists together hold exactly the pairs of the unsplit pruned list,
//   and every 100 steps (against all pairs, brute force) they hold each pair within the range
//   once, and each pair within the first far gap in the near list;
// - at every step each pair of shell s is at a gap above its gap g_s (the prune's guarantee) and,
//   but in the last shell, below g_(s+1) + twice the prune margin (within g_(s+1) + margin at the
//   prune, and each particle moves less than half the margin until the next); the far lists hold
//   no history arrays (their pairs never touch); shell s's forces were evaluated within its last
//   every_s force evaluations, and at the first after each prune or rebuild (its list is new
//   then);
// - what a measurement reads (for_each_interaction: near, far and plane records) sums on every
//   particle to the force the step applied, to round-off: the sums add the same terms in another
//   order, so they differ by at most (terms) eps (sum of |terms|) per component; and every far
//   pair's record is the viscous channel's (the one force beyond the far gap).
// Far field: one shell beyond 0.1 mm; one beyond 0 (contact: the drivers' default), where the
// near list holds the contacts and the pairs within the prune margin of touching; three shells
// (three_shells).
TEST_CASE("far field: the split lists, their gaps and the held forces a measurement reads") {
  omp_set_num_threads(1);
  std::vector<FarShell<double>> shells = one_shell<double>;
  SUBCASE("beyond a gap of 0.1 mm") {}
  SUBCASE("beyond contact") { shells = {{0, 4}}; }
  SUBCASE("three shells") { shells = three_shells<double>; }
  auto plain = dense_scene<double>({});
  auto e = dense_scene<double>(shells);
  plain.setup(), e.setup();
  const std::size_t S = shells.size();
  REQUIRE(e.neighbors.far_field());
  REQUIRE(e.neighbors.far_pairs.size() == S);
  auto split = id_pairs(e, e.neighbors.pairs);
  for (const auto& far : e.neighbors.far_pairs) {
    REQUIRE(far.size() > 1000);
    for (const auto& pr : id_pairs(e, far))
      split.insert(pr);
  }
  CHECK(split == id_pairs(plain, plain.neighbors.pairs));
  const double margin = double(e.prune_margin_of_skin * e.skin);

  std::int64_t prunes = e.neighbors.prune_count(), rebuilds = e.neighbors.rebuild_count();
  std::int64_t changes = 0;
  std::vector<std::int64_t> held(S, 0);
  for (int step = 0; step < 400; ++step) {
    e.step();
    INFO("step " << step);
    const bool changed =
        e.neighbors.prune_count() != prunes || e.neighbors.rebuild_count() != rebuilds;
    changes += changed;
    for (std::size_t s = 0; s < S; ++s) {
      INFO("shell " << s);
      const auto& far = e.neighbors.far_pairs[s];
      double closest = 1, farthest = 0;
      for (std::size_t q = 0; q < far.size(); ++q) {
        const double g = gap_of(e, std::size_t(far.a[q]), std::size_t(far.b[q]));
        closest = std::min(closest, g), farthest = std::max(farthest, g);
      }
      CHECK(closest > double(shells[s].gap));
      if (s + 1 < S) CHECK(farthest < double(shells[s + 1].gap) + 2 * margin);
      CHECK((far.hx.empty() && far.hy.empty() && far.hz.empty()));
      CHECK(e.far_age[s] >= 1);
      CHECK(e.far_age[s] <= shells[s].every);
      if (changed) CHECK(e.far_age[s] == 1);
      held[s] += e.far_age[s] > 1;
    }
    CHECK(e.neighbors.pairs.hx.size() == e.neighbors.pairs.size());
    prunes = e.neighbors.prune_count(), rebuilds = e.neighbors.rebuild_count();
    if (step % 100 == 0) {
      const auto n = e.particles.size();
      // Per pair: how often it is listed, and where (0: near, s + 1: shell s).
      std::map<std::pair<std::size_t, std::size_t>, std::pair<int, std::size_t>> listed;
      const auto note = [&](const Interactions<double>& l, std::size_t where) {
        for (std::size_t q = 0; q < l.size(); ++q) {
          const auto i = std::size_t(l.a[q]), j = std::size_t(l.b[q]);
          auto& entry = listed[{std::min(i, j), std::max(i, j)}];
          ++entry.first, entry.second = where;
        }
      };
      note(e.neighbors.pairs, 0);
      for (std::size_t s = 0; s < S; ++s)
        note(e.neighbors.far_pairs[s], s + 1);
      int missing = 0, twice = 0, far_within = 0;
      const auto& p = e.particles;
      // z is not periodic; radii are at most 0.75 mm (test::random_spheres)
      const double reach = 2 * 0.75e-3 + double(e.model.max_gap());
      for (std::size_t i = 0; i < n; ++i)
        for (std::size_t j = i + 1; j < n; ++j) {
          if (std::abs(double(p.z[i]) - double(p.z[j])) > reach) continue;
          const double g = gap_of(e, i, j);
          if (!(g < double(e.model.max_gap()))) continue;
          const auto it = listed.find({i, j});
          missing += it == listed.end();
          if (it == listed.end()) continue;
          twice += it->second.first > 1;
          far_within += it->second.second > 0 && g <= double(shells[0].gap);
        }
      CHECK(missing == 0);
      CHECK(twice == 0);
      CHECK(far_within == 0);
      std::vector<std::array<double, 3>> sum(n, {0, 0, 0}), size(n, {0, 0, 0});
      std::vector<double> terms(n, 0);
      int far_records = 0, far_off_channel = 0;
      for_each_interaction(e, [&](const auto& r) {
        if (!r.plane) {
          const auto it = listed.find({std::min(r.a, r.b), std::max(r.a, r.b)});
          if (it != listed.end() && it->second.second > 0)
            ++far_records,
                far_off_channel += r.channel != e.far_forces[it->second.second - 1].sole_channel;
        }
        const double f[3] = {r.force.x, r.force.y, r.force.z};
        for (int a = 0; a < 3; ++a) {
          sum[r.a][a] += f[a], size[r.a][a] += std::abs(f[a]);
          if (!r.plane) sum[r.b][a] -= f[a], size[r.b][a] += std::abs(f[a]);
        }
        ++terms[r.a];
        if (!r.plane) ++terms[r.b];
      });
      CHECK(far_records > 0);
      for (const auto& forces : e.far_forces)
        CHECK(forces.sole_channel == 1); // viscous
      CHECK(far_off_channel == 0);
      const double eps = std::numeric_limits<double>::epsilon();
      for (std::size_t k = 0; k < n; ++k) {
        const double applied[3] = {p.fx[k], p.fy[k], p.fz[k]};
        for (int a = 0; a < 3; ++a)
          CHECK(std::abs(sum[k][a] - applied[a]) <= (terms[k] + 1) * eps * size[k][a]);
      }
    }
  }
  // Power: the lists changed during the run, and each shell held its forces at a third or more
  // of the steps it could (a shell held K steps can at (K - 1)/K of them; the scene relaxes at
  // first, so prunes come often).
  CHECK(changes >= 3);
  for (std::size_t s = 0; s < S; ++s)
    CHECK(3 * held[s] * shells[s].every > 400 * (shells[s].every - 1));
}

// Claim: the far field keeps the engine's fixed-order sums, so 1 and 2 threads give the same
// trajectories bit for bit (float and double), through prunes, rebuilds and held steps, with
// three shells (their sums added in shell order).
TEST_CASE_TEMPLATE("far field: 1 and 2 threads give bit-identical trajectories", T, float, double) {
  const auto run = [](int threads) {
    omp_set_num_threads(threads);
    auto e = dense_scene<T>(three_shells<T>);
    e.setup();
    e.run(300);
    CHECK(e.neighbors.prune_count() >= 2);
    CHECK(e.neighbors.rebuild_count() >= 2);
    REQUIRE(e.neighbors.far_pairs.size() == 3);
    for (const auto& far : e.neighbors.far_pairs)
      CHECK(!far.a.empty());
    omp_set_num_threads(1);
    return e.particles;
  };
  const auto one = run(1), two = run(2);
  CHECK(one.id == two.id);
  CHECK(one.x == two.x);
  CHECK(one.vz == two.vz);
  CHECK(one.wz == two.wz);
}

// Claim: a checkpoint holds each shell's list, held forces and age, so an engine restored from it
// steps on exactly as the one that wrote it (bit for bit), the checkpoint written mid-hold (after
// 37 steps or more, once the shells held 2, 4 and 8 steps are at different ages). And one written
// after the far field was switched off holds no shells and restores as exactly.
TEST_CASE("far field: a checkpoint restores the shells' held forces and ages exactly") {
  omp_set_num_threads(1);
  const auto file = std::filesystem::temp_directory_path() / "dem_far_shells.ckpt";
  const auto round_trip = [&](auto& e, int steps) {
    io::CheckpointWriter w;
    io::save_engine(w, e);
    w.save(file, nlohmann::json::object());
    auto restored = dense_scene<double>({});
    io::CheckpointReader r(file);
    io::load_engine(r, restored);
    restored.setup(true);
    REQUIRE(restored.far_field == e.far_field);
    CHECK(restored.far_age == e.far_age);
    e.run(steps), restored.run(steps);
    CHECK(restored.particles.x == e.particles.x);
    CHECK(restored.particles.vz == e.particles.vz);
    CHECK(restored.particles.wx == e.particles.wx);
  };
  auto e = dense_scene<double>(three_shells<double>);
  e.setup();
  e.run(37);
  // Mid-hold: every shell's next step uses its restored held forces (age < K), at different ages.
  const auto mid_hold = [&] {
    bool held = e.far_age[0] != e.far_age[2];
    for (std::size_t s = 0; s < e.far_field.size(); ++s)
      held = held && e.far_age[s] < e.far_field[s].every;
    return held;
  };
  for (int extra = 0; extra < 200 && !mid_hold(); ++extra) // prunes reset them
    e.step();
  REQUIRE(mid_hold());
  round_trip(e, 60);
  e.far_field.clear();
  e.setup();
  e.run(5);
  CHECK(e.far_forces.empty());
  round_trip(e, 20);
  std::filesystem::remove(file);
}

// Scene: two spheres (R = 0.6 and 0.5 mm) approach head-on from a gap of 1 mm at 0.2 m/s under
// lubrication only (eta = 0.02 Pa s, range 1.25 mm), once evaluated at every step and once with
// the far field beyond 0.3 mm held for K = 16 steps; followed down to the far gap. Claim: the held
// run's relative velocity stays within the hold's bound of the every-step run's. A force held from
// the evaluation e to step s differs from the every-step force by at most the variation of that
// force over [e, s]; summed over a hold of K - 1 steps and over the holds, the velocity error is at
// most (K - 1) dt TV(F) / m*, TV(F) the total variation of the every-step force over the run;
// doubled for the feedback of the held run's own velocity error on its force (the damping rate
// times the run's duration, c/m* T ~ 0.4 here, adds less than that).
TEST_CASE("far field: a held lubrication force lags the every-step one by at most the hold") {
  using T = double;
  const double r1 = 6e-4, r2 = 5e-4, gap0 = 1e-3, v0 = 0.2, far_gap = 3e-4;
  const int K = 16;
  const auto make = [&](int every) {
    Material m{"glass", 1e7, 0.3, 2650, 0.8, 0.5};
    PitoisLubrication<T> lub{.viscosity = 0.02, .gap_min = 1.25e-5, .gap_max = 1.25e-3};
    auto e = test::closed_box<T>(Lubricated<T>(HertzMindlin<T>({m}, {}), lub));
    e.particles.add(0, 0, 0, r1, 2650);
    e.particles.add(r1 + r2 + gap0, 0, 0, r2, 2650);
    e.particles.vx = {v0 / 2, -v0 / 2};
    e.dt = 2e-7;
    if (every > 1) e.far_field = {{T(far_gap), every}};
    e.setup();
    return e;
  };
  auto plain = make(1), held = make(K);
  REQUIRE(held.neighbors.far_pairs.size() == 1);
  REQUIRE(held.neighbors.far_pairs[0].size() == 1);
  REQUIRE(held.neighbors.pairs.size() == 0);
  const double m1 = plain.particles.mass[0], m2 = plain.particles.mass[1];
  const double m_star = m1 * m2 / (m1 + m2);
  const auto relative_v = [](const auto& e) { return e.particles.vx[0] - e.particles.vx[1]; };
  const auto gap = [&](const auto& e) { return e.particles.x[1] - e.particles.x[0] - r1 - r2; };
  double variation = 0, force = plain.particles.fx[0], worst = 0;
  int steps = 0;
  bool held_seen = false;
  while (gap(plain) > far_gap && steps < 200000) {
    plain.step(), held.step(), ++steps;
    variation += std::abs(plain.particles.fx[0] - force), force = plain.particles.fx[0];
    held_seen |= held.far_age[0] == K;
    const double bound = 2 * (K - 1) * plain.dt * variation / m_star;
    worst = std::max(worst, std::abs(relative_v(held) - relative_v(plain)) / bound);
  }
  INFO("steps " << steps << ", velocity change " << v0 - relative_v(plain));
  CHECK(held_seen);
  CHECK(v0 - relative_v(plain) > 0.05 * v0); // the lubrication acted
  CHECK(worst <= 1);
  CHECK(relative_v(held) != relative_v(plain)); // the hold changed something
}

// A test-only force without history reaching 0.2 mm (a potential's tail; its force is zero here),
// to compose with lubrication: two forces act beyond contact.
struct Reach {
  using real = double;
  static constexpr int channels = 1;
  static constexpr std::array<std::string_view, 1> channel_names{"reach"};
  static constexpr bool has_history = false, needs_rotation = false;
  double max_gap() const { return 2e-4; }
  int material_count() const { return 1; }
  template <class B>
  void evaluate(const PairKinematics<B>&, Vec3<B>&, ChannelForce<B>* out) const {
    out[0] = {};
  }
};

// The far field holds one channel's forces: the model names it from the ranges of its parts.
// The dense scene's springs with lubrication, above gap 0: Pitois alone (channel 1, viscous);
// above a negative gap the spring acts too (overlaps), and above gap_max nothing does. Dry
// (Hertz-Mindlin): nothing beyond contact, and within it a force with history.
TEST_CASE("far field: one channel acts beyond the far gap (channel_beyond)") {
  const auto lub = dense_lubricated<double>();
  const double gap_max = lub.get<PitoisLubrication<double>>().gap_max;
  CHECK(lub.channel_beyond(0.0) == 1);
  CHECK(lub.channel_beyond(0.5 * gap_max) == 1);
  CHECK(lub.channel_beyond(-1e-6) == -1);
  CHECK(lub.channel_beyond(gap_max) == -1);
  CHECK(Dry<double>().channel_beyond(0.0) == -1);
  CHECK(Dry<double>().channel_beyond(-1e-6) == -1);
  // With Reach: both act up to 0.2 mm (no one channel), lubrication alone beyond (channel 1).
  const Compose<Reach, PitoisLubrication<double>> reach({}, lub.get<PitoisLubrication<double>>());
  CHECK(reach.channel_beyond(1e-4) == -1);
  CHECK(reach.channel_beyond(2e-4) == 1);
}

// Bad far-field settings are refused at setup, naming the key, the value and what is allowed.
TEST_CASE("far field: bad settings are refused at setup") {
  const auto message = [](auto&& edit) {
    auto e = dense_scene<double>(three_shells<double>);
    edit(e);
    try {
      e.setup();
    } catch (const InputError& x) {
      return std::string(x.what());
    }
    return std::string("no error");
  };
  using E = decltype(dense_scene<double>({}));
  const auto refuses = [&](auto&& edit, const std::string& text) {
    const std::string got = message(edit);
    INFO(got);
    CHECK(got.find(text) != std::string::npos);
  };
  refuses([](E& e) { e.far_field[1].every = 0; }, "far_field[1].every = 0 is not allowed");
  refuses([](E& e) { e.far_field[2].gap = 4e-4; },
          "far_field[2].gap = 0.0004 m; allowed: far_field[1].gap = 0.0001 m < gap < the model's "
          "range 0.0004 m");
  refuses([](E& e) { e.far_field[1].gap = 0; },
          "far_field[1].gap = 0 m; allowed: far_field[0].gap = 0 m < gap");
  refuses([](E& e) { e.far_field[0].gap = -1e-5; },
          "far_field[0].gap = -1e-05 m; allowed: 0 <= gap");
  refuses([](E& e) { e.prune_margin_of_skin = 0; },
          "the far field needs a pruned pair list; prune_margin_of_skin = 0");
  refuses([](E& e) { e.damping_scheme = DampingScheme::backward_euler; },
          "the far field with damping_scheme = backward_euler");
  refuses([](E& e) { e.far_field.resize(9, {3e-4, 8}); }, "9 far shells; allowed: at most 8");
  CHECK(message([](E&) {}) == "no error");
  // A model that acts only in contact has no far field to hold.
  Engine<double, LinearSpring<double>> springs(test::dense_springs<double>());
  test::dense_start(springs);
  springs.far_field = {{0, 4}};
  try {
    springs.setup();
    FAIL("a contact-only model took a far field");
  } catch (const InputError& x) {
    CHECK(std::string(x.what()).find("far_field: the model acts only in contact") !=
          std::string::npos);
  }
}

// held_shells, the rule shear_cell holds its shells by, on a made-up limit that grows linearly
// with the gap, l(g) = c dt (1 + g/u), so that the expected holds are worked out by hand: shells
// beyond 0, 2u, 4u and 8u (2^s u) have limits of c, 3c, 5c and 9c steps. Auto holds shell 0 for
// the largest K <= 8 within half its limit, each wider shell for K_0 times its limit over shell
// 0's, within half its own; a case's K_0 = 2 scales the same ratios; shells at or beyond gap_max
// are left out, and a shell held no longer than the one inside joins it. Units of powers of two
// (dt = 1/8 s, u = 1/4 m), so that every product is exact and each floor lands where worked out.
TEST_CASE("held_shells: each shell at the same fraction of its own limit, as worked out by hand") {
  const double dt = 0.125, u = 0.25, wide = 10 * u;
  const auto rule = [&](double c, int every, double gap_max = 2.5, int shells = 4) {
    const auto limit = [&](double gap) { return c * dt * (1 + gap / u); };
    return held_shells<double>(0, u, gap_max, shells, every, dt, limit);
  };
  using S = std::vector<FarShell<double>>;
  // c = 10: K_0 = 5 (half of 10 steps), then 5 x 3, 5 x 5, 5 x 9, each half its own limit.
  CHECK(rule(10, 0) == S{{0, 5}, {2 * u, 15}, {4 * u, 25}, {8 * u, 45}});
  CHECK(rule(10, 2) == S{{0, 2}, {2 * u, 6}, {4 * u, 10}, {8 * u, 18}});
  CHECK(rule(10, 1).empty());                                       // every pair at every step
  CHECK(rule(10, 0, 5 * u) == S{{0, 5}, {2 * u, 15}, {4 * u, 25}}); // 8u is past gap_max
  CHECK(rule(10, 0, wide, 2) == S{{0, 5}, {2 * u, 15}});            // two shells asked for
  CHECK(rule(100, 0) == S{{0, 8}, {2 * u, 24}, {4 * u, 40}, {8 * u, 72}}); // K_0 capped at 8
  // c = 1.5: half of shell 0's limit is under a step (K_0 = 1, it joins the near list); the wider
  // shells take min(K_0 ratio, half their limit): min(3, 2), min(5, 3), min(9, 6).
  CHECK(rule(1.5, 0) == S{{2 * u, 2}, {4 * u, 3}, {8 * u, 6}});
  // A far gap past the unit gap (2u, c = 10): the wider shells from 2^s times it (4u, 8u; 16u is
  // past gap_max). Shell 0's limit is 30 steps, so K_0 = 8 (the cap), then floor(8 x 50/30) = 13
  // and 8 x 90/30 = 24 steps.
  const auto limit = [&](double gap) { return 10 * dt * (1 + gap / u); };
  CHECK(held_shells<double>(2 * u, u, wide, 4, 0, dt, limit) ==
        S{{2 * u, 8}, {4 * u, 13}, {8 * u, 24}});
  // A limit flat in the gap: every shell would be held as long as shell 0, so they all join it.
  const auto flat = [&](double) { return 10 * dt; };
  CHECK(held_shells<double>(0, u, wide, 4, 0, dt, flat) == S{{0, 5}});
  // Nothing damps (an infinite limit): auto holds one shell for the longest K, 8.
  const auto none = [](double) { return std::numeric_limits<double>::infinity(); };
  CHECK(held_shells<double>(0, u, wide, 4, 0, dt, none) == S{{0, 8}});
}
