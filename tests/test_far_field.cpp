// The far field (Engine::far_every, NeighborList's far list): pairs beyond a far gap evaluated
// every few steps, their forces held in between (multiple time stepping).
#include "collisions.hpp"
#include "core/contacts.hpp"
#include "scenes.hpp"
#include <doctest/doctest.h>
#include <map>
#include <omp.h>
#include <set>
#include <utility>

using namespace dem;

namespace {
using test::dense_lubricated;

// Scene: test::dense_start (3000 spheres placed at random between two walls, random velocities
// and spins, dt 2e-5 s) with the lubricated springs of test::dense_lubricated (range a gap of
// 0.4 mm); far_every = `every` beyond a gap of `far_gap` (default 0.1 mm, a quarter of the range).
template <class T>
Engine<T, decltype(dense_lubricated<T>())> dense_scene(int every, double far_gap = 1e-4) {
  Engine<T, decltype(dense_lubricated<T>())> e(dense_lubricated<T>());
  test::dense_start(e);
  e.far_every = every;
  e.far_gap = T(far_gap);
  return e;
}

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

// Claims, in the dense scene with far_every = 4, over 400 steps (prunes and rebuilds included):
// - at setup the near and far lists together hold exactly the pairs of the unsplit pruned list,
//   and every 100 steps (against all pairs, brute force) they hold each pair within the range
//   once, and each pair within the far gap in the near list;
// - at every step each far pair is at a gap above the far gap (the prune's guarantee), the far
//   list holds no history arrays (its pairs never touch), and the far forces were evaluated within
//   the last 4 force evaluations, and at the first after each prune or rebuild (the far list is new
//   then);
// - what a measurement reads (for_each_interaction: near, far and plane records) sums on every
//   particle to the force the step applied, to round-off: the sums add the same terms in another
//   order, so they differ by at most (terms) eps (sum of |terms|) per component; and every far
//   pair's record is the viscous channel's (the one force beyond the far gap).
// Far gaps: 0.1 mm, and 0 (contact: the drivers' default), where the near list holds the contacts
// and the pairs within the prune margin of touching.
TEST_CASE("far field: the split lists, their gaps and the held forces a measurement reads") {
  omp_set_num_threads(1);
  double far_gap = 1e-4;
  SUBCASE("beyond a gap of 0.1 mm") {}
  SUBCASE("beyond contact") { far_gap = 0; }
  auto plain = dense_scene<double>(1);
  auto e = dense_scene<double>(4, far_gap);
  plain.setup(), e.setup();
  REQUIRE(e.neighbors.far_field());
  REQUIRE(e.neighbors.far_pairs.size() > 1000);
  auto split = id_pairs(e, e.neighbors.pairs);
  for (const auto& pr : id_pairs(e, e.neighbors.far_pairs))
    split.insert(pr);
  CHECK(split == id_pairs(plain, plain.neighbors.pairs));

  std::int64_t prunes = e.neighbors.prune_count(), rebuilds = e.neighbors.rebuild_count();
  std::int64_t changes = 0, held = 0;
  for (int s = 0; s < 400; ++s) {
    e.step();
    const auto& far = e.neighbors.far_pairs;
    double closest = 1;
    for (std::size_t q = 0; q < far.size(); ++q)
      closest = std::min(closest, gap_of(e, std::size_t(far.a[q]), std::size_t(far.b[q])));
    INFO("step " << s);
    CHECK(closest > double(e.far_gap));
    CHECK((far.hx.empty() && far.hy.empty() && far.hz.empty()));
    CHECK(e.neighbors.pairs.hx.size() == e.neighbors.pairs.size());
    CHECK(e.far_age >= 1);
    CHECK(e.far_age <= 4);
    const bool changed =
        e.neighbors.prune_count() != prunes || e.neighbors.rebuild_count() != rebuilds;
    if (changed) {
      CHECK(e.far_age == 1);
      ++changes;
    }
    held += e.far_age > 1;
    prunes = e.neighbors.prune_count(), rebuilds = e.neighbors.rebuild_count();
    if (s % 100 == 0) {
      const auto n = e.particles.size();
      std::map<std::pair<std::size_t, std::size_t>, int> listed; // +1 near, +10 far
      for (const Interactions<double>* l : {&std::as_const(e.neighbors.pairs), &far})
        for (std::size_t q = 0; q < l->size(); ++q) {
          const auto i = std::size_t(l->a[q]), j = std::size_t(l->b[q]);
          listed[{std::min(i, j), std::max(i, j)}] += l == &far ? 10 : 1;
        }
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
          const int code = it == listed.end() ? 0 : it->second;
          missing += code == 0, twice += code == 11 || code == 2 || code == 20;
          far_within += code == 10 && g <= double(e.far_gap);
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
          if (it != listed.end() && it->second == 10)
            ++far_records, far_off_channel += r.channel != e.far_forces.sole_channel;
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
      CHECK(e.far_forces.sole_channel == 1); // viscous
      CHECK(far_off_channel == 0);
      const double eps = std::numeric_limits<double>::epsilon();
      for (std::size_t k = 0; k < n; ++k) {
        const double applied[3] = {p.fx[k], p.fy[k], p.fz[k]};
        for (int a = 0; a < 3; ++a)
          CHECK(std::abs(sum[k][a] - applied[a]) <= (terms[k] + 1) * eps * size[k][a]);
      }
    }
  }
  // Power: the lists changed during the run, and a third of the steps or more held the far
  // forces (at most 3 of 4 can; the scene relaxes at first, so prunes come often).
  CHECK(changes >= 3);
  CHECK(3 * held > 400);
}

// Claim: the far field keeps the engine's fixed-order sums, so 1 and 2 threads give the same
// trajectories bit for bit (float and double), through prunes, rebuilds and held steps.
TEST_CASE_TEMPLATE("far field: 1 and 2 threads give bit-identical trajectories", T, float, double) {
  const auto run = [](int threads) {
    omp_set_num_threads(threads);
    auto e = dense_scene<T>(4);
    e.setup();
    e.run(300);
    CHECK(e.neighbors.prune_count() >= 2);
    CHECK(e.neighbors.rebuild_count() >= 2);
    CHECK(!e.neighbors.far_pairs.a.empty());
    omp_set_num_threads(1);
    return e.particles;
  };
  const auto one = run(1), two = run(2);
  CHECK(one.id == two.id);
  CHECK(one.x == two.x);
  CHECK(one.vz == two.vz);
  CHECK(one.wz == two.wz);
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
    e.far_every = every, e.far_gap = far_gap;
    e.setup();
    return e;
  };
  auto plain = make(1), held = make(K);
  REQUIRE(held.neighbors.far_pairs.size() == 1);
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
    held_seen |= held.far_age == K;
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
    auto e = dense_scene<double>(4);
    edit(e);
    try {
      e.setup();
    } catch (const InputError& x) {
      return std::string(x.what());
    }
    return std::string("no error");
  };
  using E = decltype(dense_scene<double>(4));
  CHECK(message([](E& e) { e.far_every = 0; }).find("far_every = 0 is not allowed") !=
        std::string::npos);
  CHECK(message([](E& e) { e.far_gap = 4e-4; })
            .find("far_gap = 0.0004 m; allowed: 0 <= far_gap "
                  "< the model's range 0.0004 m") != std::string::npos);
  CHECK(message([](E& e) { e.far_gap = -1e-5; }).find("far_gap = -1e-05 m") != std::string::npos);
  CHECK(message([](E& e) {
          e.prune_margin_of_skin = 0;
        }).find("far_every = 4 needs a pruned pair list; prune_margin_of_skin = 0") !=
        std::string::npos);
  CHECK(message([](E& e) {
          e.damping_scheme = DampingScheme::backward_euler;
        }).find("far_every = 4 with damping_scheme = backward_euler") != std::string::npos);
  CHECK(message([](E&) {}) == "no error");
  // A model that acts only in contact has no far field to hold.
  Engine<double, LinearSpring<double>> springs(test::dense_springs<double>());
  test::dense_start(springs);
  springs.far_every = 4;
  try {
    springs.setup();
    FAIL("a contact-only model took far_every = 4");
  } catch (const InputError& x) {
    CHECK(std::string(x.what()).find("far_every = 4: the model acts only in contact") !=
          std::string::npos);
  }
}
