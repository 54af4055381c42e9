// Scene: random polydisperse spheres (d in 1-1.5 mm), dense and dilute, several seeds, many of
// them straddling the periodic boundaries. Claim: the Verlet list holds exactly the pairs a
// brute-force O(N^2) search over minimum images finds within R_i + R_j + gap + skin, less the
// pairs of one rigid body (seed 2 glues a third of the spheres to each of two bodies).
#include "scenes.hpp"
#include <algorithm>
#include <array>
#include <cmath>
#include <doctest/doctest.h>
#include <map>
#include <omp.h>
#include <random>
#include <set>
#include <span>

using namespace dem;

template <class T>
std::set<std::pair<std::int64_t, std::int64_t>> brute_force(const Particles<T>& p,
                                                            const Box<T>& box, T reach_extra) {
  std::set<std::pair<std::int64_t, std::int64_t>> s;
  for (std::size_t i = 0; i < p.size(); ++i)
    for (std::size_t j = i + 1; j < p.size(); ++j) {
      if (p.body[i] != free_body && p.body[i] == p.body[j]) continue;
      const T dx = box.minimum_image(p.x[i] - p.x[j], 0),
              dy = box.minimum_image(p.y[i] - p.y[j], 1),
              dz = box.minimum_image(p.z[i] - p.z[j], 2);
      const T reach = p.radius[i] + p.radius[j] + reach_extra;
      if (dx * dx + dy * dy + dz * dz < reach * reach) s.insert(std::minmax(p.id[i], p.id[j]));
    }
  return s;
}

TEST_CASE_TEMPLATE("pair list equals brute-force enumeration with periodic images", T, float,
                   double) {
  for (double phi : {0.05, 0.3, 0.6})
    for (unsigned seed : {1u, 2u, 3u}) {
      Particles<T> p;
      Box<T> box;
      test::random_spheres(p, box, 400, phi, seed);
      if (seed == 2)
        for (std::size_t k = 0; k < p.size(); ++k)
          p.body[k] = index_t<T>(k % 3) - 1; // free, body 0, body 1 in turn
      const T skin = T(2e-4), gap = T(seed == 3 ? 1.25e-3 : 0.0);
      NeighborList<T> nl;
      nl.configure(gap, skin, 1);
      nl.rebuild(p, box, {});
      std::set<std::pair<std::int64_t, std::int64_t>> listed;
      std::size_t across_boundary = 0;
      for (std::size_t q = 0; q < nl.pairs.size(); ++q) {
        const auto i = std::size_t(nl.pairs.a[q]), j = std::size_t(nl.pairs.b[q]);
        CHECK(i < j);
        CHECK(listed.insert(std::minmax(p.id[i], p.id[j])).second); // no duplicates
        if (std::abs(p.x[i] - p.x[j]) > box.length(0) / 2 ||
            std::abs(p.y[i] - p.y[j]) > box.length(1) / 2)
          ++across_boundary;
      }
      CHECK(listed == brute_force(p, box, gap + skin));
      if (phi > 0.1) CHECK(across_boundary > 0); // the periodic images were exercised
    }
}

// The same scenes with pruning (margin a quarter of the skin). Claim: after the rebuild and after
// each prune, the pair list holds exactly the brute-force pairs within R_i + R_j + gap + margin
// (of the candidates, which are the pairs within the skin), in the candidates' order (each entry
// i < j once); between prunes, with every particle moved by less than margin/2 in a random
// direction, every pair within R_i + R_j + gap is still listed (the pruning criterion). Power:
// the prunes changed the list (pairs came in and left).
TEST_CASE_TEMPLATE("a pruned pair list holds the pairs within the margin, and every pair in range",
                   T, float, double) {
  std::size_t changed = 0;
  for (double phi : {0.3, 0.6})
    for (unsigned seed : {1u, 3u}) {
      Particles<T> p;
      Box<T> box;
      test::random_spheres(p, box, 400, phi, seed);
      const T skin = T(2e-4), margin = skin / 4, gap = T(seed == 3 ? 1.25e-3 : 0.0);
      NeighborList<T> nl;
      nl.configure(gap, skin, 1, margin);
      REQUIRE(nl.pruning());
      nl.rebuild(p, box, {});
      const auto listed = [&] {
        std::set<std::pair<std::int64_t, std::int64_t>> s;
        for (std::size_t q = 0; q < nl.pairs.size(); ++q) {
          const auto i = std::size_t(nl.pairs.a[q]), j = std::size_t(nl.pairs.b[q]);
          CHECK(i < j);
          CHECK(s.insert(std::minmax(p.id[i], p.id[j])).second);
        }
        return s;
      };
      CHECK(listed() == brute_force(p, box, gap + margin));
      CHECK(nl.candidate_count() > nl.pairs.size());
      std::mt19937_64 rng(seed);
      std::uniform_real_distribution<double> u(-1, 1);
      auto before = listed();
      for (int prune = 0; prune < 3; ++prune) {
        // Moves of up to 0.99 margin/2 in each of a few sub-steps: below the prune criterion
        // in total (each particle's displacement since the prune stays below margin/2).
        std::vector<std::array<double, 3>> dir(p.size());
        for (auto& d : dir) {
          d = {u(rng), u(rng), u(rng)};
          const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
          for (auto& c : d)
            c *= 0.99 * double(margin) / 2 / len / 4;
        }
        for (int sub = 0; sub < 4; ++sub) {
          for (std::size_t k = 0; k < p.size(); ++k)
            p.x[k] += T(dir[k][0]), p.y[k] += T(dir[k][1]), p.z[k] += T(dir[k][2]);
          CHECK(nl.upkeep(p, box, nl.displacements(p, 0, p.size())) ==
                NeighborList<T>::Upkeep::none);
          const auto in_range = brute_force(p, box, gap), now = listed();
          CHECK(std::includes(now.begin(), now.end(), in_range.begin(), in_range.end()));
        }
        nl.prune(p, box);
        const auto after = listed();
        CHECK(after == brute_force(p, box, gap + margin));
        changed += after != before;
        before = after;
      }
    }
  CHECK(changed > 0);
}

// Scene: 400 random spheres (phi 0.6), a pruned dry list with a history on every third entry,
// then every sphere moved by up to a margin per axis, so candidates enter and leave the pruned
// list. Claim: a prune on 1, 2 or 3 threads, and on a team of 1 where 3 are asked for (a nested
// region), gives the same list, per-particle incidence and histories (each thread prunes and
// indexes its own range, core/pair_list.hpp and
// core/interactions.hpp), and those are what the definitions give: a selected candidate keeps the
// history it had in the old list (zero if it was not listed), and particle k's incidence holds
// exactly its entries (2q as side a, 2q + 1 as side b) in increasing order. Exact: nothing is
// computed, only copied and indexed.
// Runs f on one thread of an active region with nested regions inactive: the regions f opens
// get teams of 1 while omp_get_max_threads() still says what it said outside (a team smaller
// than asked). Returns that count, as f saw it.
template <class F>
int on_nested_team_of_one(F&& f) {
  const int saved_levels = omp_get_max_active_levels();
  omp_set_max_active_levels(1);
  int asked = 0;
#pragma omp parallel num_threads(2)
#pragma omp single
  {
    asked = omp_get_max_threads();
    f();
  }
  omp_set_max_active_levels(saved_levels);
  return asked;
}

TEST_CASE_TEMPLATE("a prune gives the same list, incidence and histories on any thread count", T,
                   float, double) {
  using index = typename Interactions<T>::index;
  Particles<T> p;
  Box<T> box;
  test::random_spheres(p, box, 400, 0.6, 5);
  const T skin = T(2e-4), margin = skin / 4;
  NeighborList<T> built;
  built.configure(T(0), skin, 1, margin);
  REQUIRE(built.pruning());
  built.rebuild(p, box, {});
  std::map<std::pair<index, index>, T> history; // by storage slots: a prune does not re-order
  for (std::size_t q = 0; q < built.pairs.size(); q += 3) {
    const T h = T(q + 1);
    built.pairs.hx[q] = h, built.pairs.hy[q] = -h, built.pairs.hz[q] = h / 2;
    history[{built.pairs.a[q], built.pairs.b[q]}] = h;
  }
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t k = 0; k < p.size(); ++k)
    p.x[k] += T(u(rng) * margin), p.y[k] += T(u(rng) * margin), p.z[k] += T(u(rng) * margin);

  const int saved = omp_get_max_threads();
  std::vector<NeighborList<T>> pruned;
  for (int threads : {1, 2, 3}) {
    omp_set_num_threads(threads);
    pruned.push_back(built);
    pruned.back().prune(p, box);
  }
  // On a team of 1 while 3 threads are asked for: the prune's per-thread parts outnumber the team.
  pruned.push_back(built);
  CHECK(on_nested_team_of_one([&] { pruned.back().prune(p, box); }) == 3);
  omp_set_num_threads(saved);
  const auto& ref = pruned.front().pairs;
  for (const auto& nl : pruned) {
    CHECK(nl.pairs.a == ref.a);
    CHECK(nl.pairs.b == ref.b);
    CHECK(nl.pairs.first == ref.first);
    CHECK(nl.pairs.incident == ref.incident);
    CHECK(nl.pairs.hx == ref.hx);
    CHECK(nl.pairs.hy == ref.hy);
    CHECK(nl.pairs.hz == ref.hz);
  }

  std::size_t carried = 0, entered = 0;
  std::set<std::pair<index, index>> old_entries;
  for (std::size_t q = 0; q < built.pairs.size(); ++q)
    old_entries.insert({built.pairs.a[q], built.pairs.b[q]});
  std::vector<std::vector<index>> expected(p.size());
  for (std::size_t q = 0; q < ref.size(); ++q) {
    const auto it = history.find({ref.a[q], ref.b[q]});
    const T h = it == history.end() ? T(0) : it->second;
    CHECK(ref.hx[q] == h);
    CHECK(ref.hy[q] == -h);
    CHECK(ref.hz[q] == h / 2);
    carried += h != 0;
    entered += !old_entries.count({ref.a[q], ref.b[q]});
    expected[std::size_t(ref.a[q])].push_back(index(2 * q));
    expected[std::size_t(ref.b[q])].push_back(index(2 * q + 1));
  }
  // Per particle, in increasing order: a's and b's entries of one particle interleave in q.
  for (std::size_t k = 0; k < p.size(); ++k) {
    std::sort(expected[k].begin(), expected[k].end());
    const std::vector<index> got(ref.incident.begin() + ref.first[k],
                                 ref.incident.begin() + ref.first[k + 1]);
    CHECK(got == expected[k]);
  }
  // The scene tests the merge: histories carried, candidates newly selected, entries dropped.
  CHECK(carried > 0);
  CHECK(entered > 0);
  CHECK(carried < history.size());
}

// Moves every sphere by one sub-step of a displacement field and lets the lists' upkeep act, as
// Engine::step does; returns whether the lists were rebuilt.
template <class T, class Field>
bool move_and_upkeep(Particles<T>& p, const Box<T>& box, NeighborList<T>& nl,
                     std::span<const Plane<T>> walls, Field field) {
  for (std::size_t k = 0; k < p.size(); ++k) {
    const auto d = field(k);
    p.x[k] += T(d[0]), p.y[k] += T(d[1]), p.z[k] += T(d[2]);
  }
  switch (nl.upkeep(p, box, nl.displacements(p, 0, p.size()))) {
  case NeighborList<T>::Upkeep::rebuild:
    nl.rebuild(p, box, walls);
    return true;
  case NeighborList<T>::Upkeep::prune:
    nl.prune(p, box);
    return false;
  case NeighborList<T>::Upkeep::none:
    return false;
  }
  return false;
}

// Scene: the random spheres (dense and dilute; contact range, pruned and not; a lubrication range,
// pruned) carried for 150 sub-steps by a common drift along x and y of 0.2 skin per sub-step, a
// shear along x growing with height (0.02 skin per sub-step across the box) and each sphere's own
// constant velocity (0.02 skin per sub-step, random direction: neighbours close in on each
// other steadily). Claim: at every sub-step every pair within R_i + R_j + gap is listed (the
// bounds measured from the shifted reference are sound). Power: the drift alone moves every
// sphere 0.2 skin per sub-step, so the plain bound (max |d| above skin/2) rebuilds every third
// sub-step, 50 times; the shifted one, fewer than a third of that. (With the bound's factor 2
// dropped, pairs go missing: checked by hand.)
TEST_CASE_TEMPLATE("lists measured from a shifted reference follow a drift and a shear", T, float,
                   double) {
  struct Config {
    double phi, gap_of_skin, margin_of_skin;
  };
  for (const Config c : {Config{0.3, 0, 0}, Config{0.6, 0, 0.25}, Config{0.6, 5, 0.25}}) {
    Particles<T> p;
    Box<T> box;
    test::random_spheres(p, box, 300, c.phi, 5);
    const T skin = T(2e-4), gap = T(c.gap_of_skin) * skin;
    NeighborList<T> nl;
    nl.configure(gap, skin, 1, T(c.margin_of_skin) * skin);
    nl.rebuild(p, box, {});
    const double height = double(box.upper[2] - box.lower[2]), s = double(skin);
    std::mt19937_64 rng(11);
    std::normal_distribution<double> g(0, 1);
    std::map<std::int64_t, std::array<double, 3>> own; // by id: storage order changes
    for (std::size_t k = 0; k < p.size(); ++k) {
      std::array<double, 3> v{g(rng), g(rng), g(rng)};
      const double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
      for (auto& vc : v)
        vc *= 0.02 * s / len;
      own[p.id[k]] = v;
    }
    std::int64_t rebuilds = 0, missing = 0;
    for (int sub = 0; sub < 150; ++sub) {
      rebuilds += move_and_upkeep<T>(p, box, nl, {}, [&](std::size_t k) {
        const auto& v = own[p.id[k]];
        return std::array<double, 3>{0.16 * s + 0.02 * s * double(p.z[k]) / height + v[0],
                                     0.12 * s + v[1], v[2]};
      });
      std::set<std::pair<std::int64_t, std::int64_t>> listed;
      for (std::size_t q = 0; q < nl.pairs.size(); ++q)
        listed.insert(
            std::minmax(p.id[std::size_t(nl.pairs.a[q])], p.id[std::size_t(nl.pairs.b[q])]));
      for (const auto& pair : brute_force(p, box, gap))
        missing += !listed.contains(pair);
    }
    CHECK(missing == 0);
    CHECK(rebuilds < 50 / 3);
  }
}

// Scene: the random spheres raised 0.3 mm above a plane at z = 0, all moving together 0.2 skin
// per sub-step along x and 0.03 skin toward that plane, 100 sub-steps (3 skins in all); then the
// same with only a plane at the top (normal -z), which they leave. Claim: every sphere within
// R + gap of the bottom plane is in the plane list at every sub-step. Power: no pair moves
// relative to another, so the pair bounds never ask for a rebuild (one step's move, 0.2 skin,
// against half the skin); the bottom plane's does once the spheres have come a skin closer, at
// sub-steps 34 and 68: 2 rebuilds (the plain bound: every third sub-step, 33), and the top
// plane's never (a sign error in its corner bound would swap the two counts). (The margin, a
// quarter of the skin, is below two steps' move: the list prunes every sub-step.)
TEST_CASE_TEMPLATE("a plane list follows spheres drifting toward its plane", T, float, double) {
  struct Config {
    bool bottom;
    std::int64_t rebuilds;
  };
  for (const Config c : {Config{true, 2}, Config{false, 0}}) {
    Particles<T> p;
    Box<T> box;
    test::random_spheres(p, box, 300, 0.5, 6);
    for (std::size_t k = 0; k < p.size(); ++k)
      p.z[k] += T(3e-4);
    box.upper[2] += T(3e-4);
    const T skin = T(2e-4);
    const std::vector<Plane<T>> walls{c.bottom ? Plane<T>{{0, 0, 0}, {0, 0, 1}, 0}
                                               : Plane<T>{{0, 0, box.upper[2]}, {0, 0, -1}, 0}};
    NeighborList<T> nl;
    nl.configure(0, skin, 1, skin / 4);
    nl.rebuild(p, box, walls);
    std::int64_t rebuilds = 0, missing = 0, near = 0;
    for (int sub = 0; sub < 100; ++sub) {
      rebuilds += move_and_upkeep<T>(p, box, nl, walls, [&](std::size_t) {
        return std::array<double, 3>{0.2 * double(skin), 0, -0.03 * double(skin)};
      });
      std::set<std::size_t> listed;
      for (std::size_t q = 0; q < nl.planes.size(); ++q)
        listed.insert(std::size_t(nl.planes.a[q]));
      if (c.bottom)
        for (std::size_t k = 0; k < p.size(); ++k)
          if (p.z[k] < p.radius[k]) ++near, missing += !listed.contains(k);
    }
    CHECK((near > 0) == c.bottom);
    CHECK(missing == 0);
    CHECK(rebuilds == c.rebuilds);
  }
}

// Scene: 400 random spheres between a floor and a ceiling, each moved half a mean radius into the
// packing so that spheres cut both (the particles are stored in cell order, z slowest: the first
// thread's touch the floor, the last thread's the ceiling). Claim: the plane list is its
// definition on 1, 2 and 3 threads, and on a team of 1 where 3 threads are asked for (a nested
// region, rebuilding the list the 3-thread run built: its 3 threads' parts must not survive): the
// entries touching their plane (d < R), then the others within R + skin, each part in storage
// order (sphere, then plane), with d the same expression the list build evaluates, so the
// comparison is exact. Power: each part holds entries of both planes (asserted), so one near and
// far part per thread concatenated, or the threads' parts in another order, differ from it on 2
// and 3 threads (checked by hand for the first).
TEST_CASE_TEMPLATE("a plane list is its definition on any thread count", T, float, double) {
  using index = typename Interactions<T>::index;
  Particles<T> p;
  Box<T> box;
  test::random_spheres(p, box, 400, 0.5, 7);
  const T skin = T(2e-4);
  const std::vector<Plane<T>> walls{Plane<T>{{0, 0, T(3e-4)}, {0, 0, 1}, 0},
                                    Plane<T>{{0, 0, box.upper[2] - T(3e-4)}, {0, 0, -1}, 0}};
  const int saved = omp_get_max_threads();
  std::vector<Interactions<T>> lists;
  std::vector<Particles<T>> stored; // each rebuild sorts the spheres: the same order every time
  NeighborList<T> nl;
  for (int threads : {1, 2, 3}) {
    omp_set_num_threads(threads);
    Particles<T> q = p;
    nl = NeighborList<T>();
    nl.configure(0, skin, 1, 0);
    nl.rebuild(q, box, walls);
    lists.push_back(nl.planes), stored.push_back(q);
  }
  Particles<T> q = p; // all histories are zero: the carry-over gives nothing
  CHECK(on_nested_team_of_one([&] { nl.rebuild(q, box, walls); }) == 3);
  lists.push_back(nl.planes), stored.push_back(q);
  omp_set_num_threads(saved);

  const auto& s = stored.front();
  std::array<std::vector<index>, 2> a, b; // near, far
  for (std::size_t k = 0; k < s.size(); ++k)
    for (std::size_t w = 0; w < walls.size(); ++w) {
      const auto& pl = walls[w];
      const T d = (s.x[k] - pl.point[0]) * pl.normal[0] + (s.y[k] - pl.point[1]) * pl.normal[1] +
                  (s.z[k] - pl.point[2]) * pl.normal[2];
      if (d < s.radius[k] + skin) {
        const std::size_t part = d < s.radius[k] ? 0 : 1;
        a[part].push_back(index(k)), b[part].push_back(index(w));
      }
    }
  for (const auto& planes : b) {
    REQUIRE(std::count(planes.begin(), planes.end(), index(0)) > 0);
    REQUIRE(std::count(planes.begin(), planes.end(), index(1)) > 0);
  }
  a[0].insert(a[0].end(), a[1].begin(), a[1].end());
  b[0].insert(b[0].end(), b[1].begin(), b[1].end());
  for (std::size_t u = 0; u < lists.size(); ++u) {
    CAPTURE(u);
    CHECK(stored[u].id == s.id);
    CHECK(lists[u].a == a[0]);
    CHECK(lists[u].b == b[0]);
    CHECK(lists[u].first == lists.front().first);
    CHECK(lists[u].incident == lists.front().incident);
  }
}

// Scene: the random spheres, all moving together 0.4 skin per sub-step along x (periodic), 150
// sub-steps (60 skins, ~1.4 box lengths). Claim: the pair bounds never ask for a rebuild (one
// step's move against half the skin), but a sphere half a period past where the last rebuild
// wrapped it does: every coordinate stays within half a period (plus a step) of the box, so a
// drift cannot grow the coordinates without bound. Power: the rebuilds come at the first sub-step
// past half a period, s* = floor(L/2 / step) + 1, and every s* after: floor(150 / s*) = 2 of them.
TEST_CASE_TEMPLATE("a common drift along a periodic axis is wrapped every half period", T, float,
                   double) {
  Particles<T> p;
  Box<T> box;
  test::random_spheres(p, box, 300, 0.5, 7);
  const T skin = T(2e-4), step = T(0.4) * skin, half = box.length(0) / 2;
  NeighborList<T> nl;
  nl.configure(0, skin, 1);
  nl.rebuild(p, box, {});
  std::int64_t rebuilds = 0, outside = 0;
  for (int sub = 0; sub < 150; ++sub) {
    rebuilds += move_and_upkeep<T>(p, box, nl, {}, [&](std::size_t) {
      return std::array<double, 3>{double(step), 0, 0};
    });
    for (std::size_t k = 0; k < p.size(); ++k)
      outside += p.x[k] < box.lower[0] - half - step || p.x[k] > box.upper[0] + half + step;
  }
  CHECK(outside == 0);
  const int first = int(half / step) + 1;
  CHECK(rebuilds == 150 / first);
  CHECK(rebuilds >= 2);
}

// A list restored into a fresh NeighborList (its arrays copied, as a checkpoint does) is kept when
// configured as it was built, and made stale (rebuilt at the next check) when configured with
// another prune margin, skin or planes: a pruned list must never be used with a margin it was not
// pruned with (a larger one would let left-out pairs come within range unseen), nor a plane list
// with a plane it was not built for (a case edited between a checkpoint and its restart).
TEST_CASE("a restored list is kept only under the configuration it was built with") {
  Particles<double> p;
  Box<double> box;
  test::random_spheres(p, box, 400, 0.5, 1);
  const double skin = 2e-4;
  const std::vector<Plane<double>> walls{Plane<double>{{0, 0, 0}, {0, 0, 1}, 0}},
      moved{Plane<double>{{0, 0, 1e-4}, {0, 0, 1}, 0}},
      other_material{Plane<double>{{0, 0, 0}, {0, 0, 1}, 1}};
  NeighborList<double> built;
  built.configure(0, skin, 1, skin / 4, walls);
  built.rebuild(p, box, walls);
  std::vector<std::vector<double>> reals;
  std::vector<std::vector<simd::list_index>> indices;
  built.for_each_array([&](auto& v) {
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, std::vector<double>>)
      reals.push_back(v);
    else
      indices.push_back(v);
  });
  const auto restore = [&](double restored_skin, double margin,
                           std::span<const Plane<double>> planes) {
    NeighborList<double> nl;
    std::size_t r = 0, i = 0;
    nl.for_each_array([&](auto& v) {
      if constexpr (std::is_same_v<std::decay_t<decltype(v)>, std::vector<double>>)
        v = reals[r++];
      else
        v = indices[i++];
    });
    nl.configure(0, restored_skin, 1, margin, planes);
    return nl;
  };
  const auto restored = [&](double restored_skin, double margin,
                            std::span<const Plane<double>> planes) {
    return restore(restored_skin, margin, planes).built_for(p);
  };
  CHECK(restored(skin, skin / 4, walls));
  CHECK(!restored(skin, skin / 2, walls));
  CHECK(!restored(skin, 0, walls));
  CHECK(!restored(2 * skin, skin / 4, walls));
  CHECK(!restored(skin, skin / 4, moved)); // a plane the plane list was not built for
  CHECK(!restored(skin, skin / 4, {}));
  CHECK(!restored(skin, skin / 4, other_material)); // the entries' material labels
  // Another box: the cells and the wrapped positions are the box's. The particles have not
  // moved, so in the box it was built in the list needs nothing.
  using Upkeep = NeighborList<double>::Upkeep;
  const auto upkeep_in = [&](const Box<double>& b) {
    auto nl = restore(skin, skin / 4, walls);
    return nl.upkeep(p, b, nl.displacements(p, 0, p.size()));
  };
  CHECK(upkeep_in(box) == Upkeep::none);
  for (int change = 0; change < 3; ++change) {
    Box<double> other = box;
    if (change == 0) other.upper[0] *= 1.5;
    if (change == 1) other.lower[2] -= 1e-3;
    if (change == 2) other.periodic[1] = !other.periodic[1];
    CHECK(upkeep_in(other) == Upkeep::rebuild);
  }
}

TEST_CASE_TEMPLATE("two cells per periodic axis: -1 and +1 neighbours coincide, no pair twice", T,
                   float, double) {
  Particles<T> p;
  Box<T> box;
  test::random_spheres(p, box, 60, 0.3, 7);
  // Make the pair-list range just under half the box: 2 cells per periodic axis.
  const T r_max = *std::max_element(p.radius.begin(), p.radius.end());
  const T skin = box.length(0) / T(2.05) - 2 * r_max;
  REQUIRE(skin > 0);
  NeighborList<T> nl;
  nl.configure(0, skin, 1);
  nl.rebuild(p, box, {});
  CHECK(nl.cells().dims()[0] == 2);
  std::set<std::pair<std::int64_t, std::int64_t>> listed;
  for (std::size_t q = 0; q < nl.pairs.size(); ++q)
    CHECK(
        listed
            .insert(std::minmax(p.id[std::size_t(nl.pairs.a[q])], p.id[std::size_t(nl.pairs.b[q])]))
            .second);
  CHECK(listed == brute_force(p, box, skin));
}

// Random spheres (overlaps allowed) and their contact-range list with a 0.2 mm skin.
template <class T>
struct ListedPacking {
  Particles<T> p;
  Box<T> box;
  NeighborList<T> nl;
  ListedPacking(std::size_t n, double solid_fraction, unsigned seed) {
    test::random_spheres(p, box, n, solid_fraction, seed);
    nl.configure(0, T(2e-4), 1);
    nl.rebuild(p, box, {});
  }
};

TEST_CASE_TEMPLATE("particles are stored in cell order after a rebuild", T, float, double) {
  ListedPacking<T> s(500, 0.4, 11);
  const auto& [p, box, nl] = s;
  for (std::size_t k = 1; k < p.size(); ++k)
    CHECK(nl.cells().cell_of(p.x[k - 1], p.y[k - 1], p.z[k - 1]) <=
          nl.cells().cell_of(p.x[k], p.y[k], p.z[k]));
}

TEST_CASE_TEMPLATE("each chunk lists its contacts first; every entry is visited once by each side",
                   T, float, double) {
  // A dense random packing (overlaps allowed) so that both parts of a chunk are populated. Within
  // a particle's entries (increasing order) the ones in contact at the rebuild come first.
  ListedPacking<T> s(2000, 0.6, 5);
  // References, not a structured binding: the lambda below captures them (clang 14, the threads
  // preset's compiler, refuses to capture structured bindings).
  const auto& p = s.p;
  const auto& box = s.box;
  const auto& nl = s.nl;
  const auto& pl = nl.pairs;
  std::vector<int> seen(pl.size(), 0), seen_as_b(pl.size(), 0);
  std::size_t near = 0;
  for (std::size_t k = 0; k < p.size(); ++k) {
    bool far_seen = false;
    std::size_t last = 0;
    pl.for_each_of(k, [&](std::size_t q, bool on_side_b) {
      if (on_side_b) {
        CHECK(std::size_t(pl.b[q]) == k);
        ++seen_as_b[q];
        return;
      }
      ++seen[q];
      CHECK(std::size_t(pl.a[q]) == k);
      CHECK((last == 0 || q > last));
      last = q;
      const auto j = std::size_t(pl.b[q]);
      const T dx = box.minimum_image(p.x[k] - p.x[j], 0),
              dy = box.minimum_image(p.y[k] - p.y[j], 1),
              dz = box.minimum_image(p.z[k] - p.z[j], 2);
      const T contact = p.radius[k] + p.radius[j];
      const bool touching = dx * dx + dy * dy + dz * dz < contact * contact;
      if (!touching) far_seen = true;
      CHECK_FALSE((touching && far_seen)); // no contact after a non-contact
      near += touching;
    });
  }
  CHECK(std::all_of(seen.begin(), seen.end(), [](int c) { return c == 1; }));
  CHECK(std::all_of(seen_as_b.begin(), seen_as_b.end(), [](int c) { return c == 1; }));
  CHECK(near > 0);
  CHECK(near < pl.size());
}
