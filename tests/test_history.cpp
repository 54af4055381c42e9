// Scene: 300 random polydisperse spheres at phi ~ 0.5 (many overlaps) under random motion, with a
// displacement per step of ~skin/4 so the list is rebuilt (and the particles re-ordered) every
// few steps. Claim: the tangential-spring history of every pair equals, bit for bit, the history a
// reference computes on a list in fixed id order that is never re-ordered; a pair that leaves
// contact has zero history. Exact equality holds because both evaluate the same scalar kernel on
// the same inputs.
#include "models/linear_spring.hpp"
#include "scenes.hpp"
#include <algorithm>
#include <cmath>
#include <doctest/doctest.h>
#include <map>

using namespace dem;

TEST_CASE_TEMPLATE("history follows its pair through 100+ rebuilds and re-orderings", T, float,
                   double) {
  Particles<T> p;
  Box<T> box;
  test::random_spheres(p, box, 300, 0.5, 42);
  LinearSpring<T> model{.k_n = T(1e3), .gamma_n = T(0), .k_t = T(8e2), .friction = T(0.5)};
  const T skin = T(1e-4), dt = T(1e-4);
  NeighborList<T> nl;
  nl.configure(0, skin, 1);
  nl.rebuild(p, box, {});
  InteractionForces<T, 1> forces;

  std::map<std::uint64_t, std::array<T, 3>> reference; // oriented from the lower id to the higher
  std::mt19937_64 rng(7);
  std::normal_distribution<double> g(0, 1);
  std::size_t checked = 0, separated = 0;
  const int steps = 400;
  for (int s = 0; s < steps; ++s) {
    for (std::size_t k = 0; k < p.size(); ++k) {
      p.vx[k] = T(g(rng) * 0.25 * skin / dt), p.vy[k] = T(g(rng) * 0.25 * skin / dt);
      p.vz[k] = T(g(rng) * 0.25 * skin / dt);
      p.wx[k] = T(g(rng) * 10), p.wy[k] = T(g(rng) * 10), p.wz[k] = T(g(rng) * 10);
      p.x[k] += dt * p.vx[k], p.y[k] += dt * p.vy[k];
      p.z[k] = std::clamp(p.z[k] + dt * p.vz[k], p.radius[k], box.upper[2] - p.radius[k]);
    }
    if (nl.upkeep(p, box, nl.displacements(p, 0, p.size())) == NeighborList<T>::Upkeep::rebuild)
      nl.rebuild(p, box, {}); // unpruned: a rebuild or nothing
    evaluate_pairs<Path::scalar>(model, p, box, nl.pairs, forces, dt);

    // Reference: particles in id order, every contact found by brute force.
    Particles<T> ref = p;
    std::vector<index_t<T>> by_id(p.size());
    for (std::size_t k = 0; k < p.size(); ++k)
      by_id[std::size_t(p.id[k])] = index_t<T>(k);
    ref.permute(by_id); // slot k now holds the particle of id k
    // Each pair is evaluated with its sides in the engine's current storage order, so that both
    // computations see identical operands (with FMA contraction a*b + c*d is not symmetric).
    // Sorted by side a, as NeighborList builds them: collect, sort, then push.
    std::vector<std::pair<index_t<T>, index_t<T>>> entries;
    for (std::size_t i = 0; i < ref.size(); ++i)
      for (std::size_t j = i + 1; j < ref.size(); ++j) {
        const T dx = box.minimum_image(ref.x[i] - ref.x[j], 0),
                dy = box.minimum_image(ref.y[i] - ref.y[j], 1),
                dz = box.minimum_image(ref.z[i] - ref.z[j], 2);
        const T reach = ref.radius[i] + ref.radius[j] + skin; // the kernel itself decides contact
        if (dx * dx + dy * dy + dz * dz < reach * reach) {
          if (by_id[i] < by_id[j])
            entries.emplace_back(index_t<T>(i), index_t<T>(j));
          else
            entries.emplace_back(index_t<T>(j), index_t<T>(i));
        }
      }
    std::sort(entries.begin(), entries.end());
    Interactions<T> list;
    for (auto [a, b] : entries)
      list.a.push_back(a), list.b.push_back(b);
    typename Interactions<T>::IndexScratch scratch;
    list.finish(ref.size(), true, scratch);
    auto orientation = [&](std::size_t q) { return list.a[q] < list.b[q] ? T(1) : T(-1); };
    for (std::size_t q = 0; q < list.size(); ++q) {
      const auto key = pair_key(std::int64_t(list.a[q]), std::int64_t(list.b[q]));
      if (auto it = reference.find(key); it != reference.end()) {
        const T o = orientation(q);
        list.hx[q] = o * it->second[0], list.hy[q] = o * it->second[1],
        list.hz[q] = o * it->second[2];
      }
    }
    InteractionForces<T, 1> ref_forces;
    evaluate_pairs<Path::scalar>(model, ref, box, list, ref_forces, dt);
    std::map<std::uint64_t, std::array<T, 3>> next;
    for (std::size_t q = 0; q < list.size(); ++q)
      if (list.hx[q] != 0 || list.hy[q] != 0 || list.hz[q] != 0) {
        const T o = orientation(q);
        next[pair_key(std::int64_t(list.a[q]), std::int64_t(list.b[q]))] = {
            o * list.hx[q], o * list.hy[q], o * list.hz[q]};
      }
    for (const auto& [key, h] : reference)
      if (!next.count(key)) ++separated;
    reference = std::move(next);

    // The engine's entries by the ids of their sides (history oriented from the lower id).
    const auto key_of = [&](std::size_t q) {
      return pair_key(p.id[std::size_t(nl.pairs.a[q])], p.id[std::size_t(nl.pairs.b[q])]);
    };
    for (std::size_t q = 0; q < nl.pairs.size(); ++q) {
      const bool a_is_low = p.id[std::size_t(nl.pairs.a[q])] < p.id[std::size_t(nl.pairs.b[q])];
      const T sgn = a_is_low ? T(1) : T(-1);
      const auto it = reference.find(key_of(q));
      const std::array<T, 3> expect =
          it == reference.end() ? std::array<T, 3>{0, 0, 0} : it->second;
      const bool same = sgn * nl.pairs.hx[q] == expect[0] && sgn * nl.pairs.hy[q] == expect[1] &&
                        sgn * nl.pairs.hz[q] == expect[2];
      if (!same) {
        FAIL_CHECK("history differs at step " << s << " for pair key " << key_of(q) << ": "
                                              << sgn * nl.pairs.hx[q] << " vs " << expect[0]);
        break;
      }
      if (it != reference.end()) ++checked;
    }
    // Every reference contact is in the engine's list (the skin rule never missed one).
    std::size_t engine_contacts = 0;
    for (std::size_t q = 0; q < nl.pairs.size(); ++q)
      engine_contacts += reference.count(key_of(q));
    CHECK(engine_contacts == reference.size());
  }
  CHECK(nl.rebuild_count() >= 100);
  CHECK(checked > 10000); // the comparison covered many pair-steps in contact
  CHECK(separated > 100); // and many pairs that separated (their history must be gone)
}

// Scene: 64 spheres (r = 0.5 mm) pressed 1 um into the plane z = 0 of a periodic 16 x 16 mm box,
// each sliding at its own constant velocity (up to 0.2 m/s) across the cells for 200 steps, the
// list rebuilt (and the spheres re-ordered by cell) at every step. Claim: every plane entry's
// tangential spring equals, bit for bit, the one of the same motion on a list built once (a
// plane entry depends only on its sphere's height and velocity, so both evaluate the same
// scalar kernel on the same inputs): the carry-over finds a plane entry by sphere id and plane.
TEST_CASE_TEMPLATE("plane history follows its sphere through rebuilds and re-orderings", T, float,
                   double) {
  const LinearSpring<T> model{.k_n = T(1e3), .gamma_n = T(0), .k_t = T(8e2), .friction = T(10)};
  const T r = T(5e-4), dt = T(1e-5);
  const auto run = [&](bool rebuild_every_step, std::int64_t& rebuilds) {
    Particles<T> p;
    Box<T> box;
    box.lower = {0, 0, T(-0.01)}, box.upper = {T(0.016), T(0.016), T(0.01)};
    box.periodic = {true, true, false};
    std::mt19937_64 rng(5);
    std::uniform_real_distribution<double> v(-0.2, 0.2);
    for (int k = 0; k < 64; ++k) {
      const auto s =
          p.add(T(0.001 + 0.002 * (k % 8)), T(0.001 + 0.002 * (k / 8)), r - T(1e-6), r, T(2650));
      p.vx[s] = T(v(rng)), p.vy[s] = T(v(rng));
    }
    const std::vector<Plane<T>> walls{Plane<T>{{0, 0, 0}, {0, 0, 1}, 0}};
    const PlaneArrays<T> arrays(walls);
    NeighborList<T> nl;
    nl.configure(0, T(1e-4), 1);
    nl.rebuild(p, box, walls);
    InteractionForces<T, 1> forces;
    for (int s = 0; s < 200; ++s) {
      for (std::size_t k = 0; k < p.size(); ++k)
        p.x[k] += dt * p.vx[k], p.y[k] += dt * p.vy[k];
      if (rebuild_every_step) nl.rebuild(p, box, walls);
      evaluate_planes<Path::scalar>(model, p, arrays, nl.planes, forces, dt);
    }
    rebuilds = nl.rebuild_count();
    std::map<std::int64_t, std::array<T, 3>> spring; // by sphere id
    for (std::size_t q = 0; q < nl.planes.size(); ++q)
      spring[p.id[std::size_t(nl.planes.a[q])]] = {nl.planes.hx[q], nl.planes.hy[q],
                                                   nl.planes.hz[q]};
    return spring;
  };
  std::int64_t rebuilt = 0, once = 0;
  const auto a = run(true, rebuilt), b = run(false, once);
  CHECK(rebuilt == 201);
  CHECK(once == 1);
  REQUIRE(a.size() == 64);
  CHECK(a == b);
  std::size_t sliding = 0; // the springs hold the ~200 steps of sliding (not reset, not zero)
  for (const auto& [id, h] : a)
    sliding += std::hypot(double(h[0]), double(h[1])) > 100 * 1e-5 * 0.01;
  CHECK(sliding > 50);
}
