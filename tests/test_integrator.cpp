// Velocity-Verlet with the linear spring-dashpot test model.
#include "core/contacts.hpp"
#include "core/parallel.hpp"
#include "models/compose.hpp"
#include "models/linear_spring.hpp"
#include "relative.hpp"
#include "scenes.hpp"
#include <algorithm>
#include <bit>
#include <doctest/doctest.h>
#include <omp.h>

using namespace dem;

namespace {

struct CollisionResult {
  double momentum_error;     // |p_after - p_before| / (m1 v1)
  double max_energy_error;   // max over the contact of |E(t) - E0| / E0, E = KE + k delta^2 / 2
  double final_energy_error; // |KE_after - KE_before| / KE_before, once apart
  double omega_dt;           // sqrt(k/m*) dt
  long steps;
};

// Scene: two spheres (R = 0.5 mm and 0.7 mm) approach head-on along x, touching at t = 0, with
// an undamped linear spring. The contact lasts pi sqrt(m*/k); dt = t_contact / steps_per_contact.
template <class T>
CollisionResult elastic_collision(int steps_per_contact) {
  LinearSpring<T> model{.k_n = T(50), .gamma_n = T(0), .k_t = T(0), .friction = T(0)};
  Engine<T, LinearSpring<T>> e(model);
  e.box.lower = {T(-0.01), T(-0.01), T(-0.01)};
  e.box.upper = {T(0.01), T(0.01), T(0.01)};
  e.box.periodic = {false, false, false};
  const T r1 = T(5e-4), r2 = T(7e-4);
  e.particles.add(T(0), T(0), T(0), r1, T(2650));
  e.particles.add(r1 + r2, T(0), T(0), r2, T(2650));
  e.particles.vx = {T(0.1), T(-0.05)};
  const double m1 = e.particles.mass[0], m2 = e.particles.mass[1];
  const double m_eff = m1 * m2 / (m1 + m2);
  const double t_contact = 3.141592653589793 * std::sqrt(m_eff / 50.0);
  e.dt = T(t_contact / steps_per_contact);
  e.skin = T(1e-4);
  e.setup();
  auto momentum = [&] {
    double s = 0;
    for (std::size_t k = 0; k < 2; ++k)
      s += double(e.particles.mass[k]) * e.particles.vx[k];
    return s;
  };
  auto kinetic = [&] {
    double s = 0;
    for (std::size_t k = 0; k < 2; ++k)
      s += 0.5 * double(e.particles.mass[k]) * double(e.particles.vx[k]) * e.particles.vx[k];
    return s;
  };
  auto energy = [&] {
    const double overlap =
        std::max(0.0, double(r1 + r2) - (double(e.particles.x[1]) - e.particles.x[0]));
    return kinetic() + 0.5 * 50.0 * overlap * overlap;
  };
  const double p0 = momentum(), k0 = kinetic();
  const long steps = long(1.5 * steps_per_contact); // contact over, spheres apart
  double max_err = 0;
  for (long s = 0; s < steps; ++s) {
    e.step();
    max_err = std::max(max_err, std::abs(energy() - k0) / k0);
  }
  return {std::abs(momentum() - p0) / (m1 * 0.1), max_err, std::abs(kinetic() - k0) / k0,
          std::sqrt(50.0 / m_eff) * double(e.dt), steps};
}

} // namespace

TEST_CASE_TEMPLATE("two-body elastic collision: momentum to round-off, energy error ~ dt^2", T,
                   float, double) {
  const double eps = std::numeric_limits<T>::epsilon();
  std::vector<double> err;
  // In float, positions near 1 mm carry an absolute round-off of ~1e-10 m against a peak overlap
  // of ~2e-5 m: a floor of ~1e-5 in the relative energy. It sits 6x below the n = 100 error and
  // at the n = 200 one, so float stops at n = 100.
  const std::vector<int> resolutions =
      std::is_same_v<T, float> ? std::vector<int>{25, 50, 100} : std::vector<int>{25, 50, 100, 200};
  for (int n : resolutions) {
    const auto r = elastic_collision<T>(n);
    // Each half-kick rounds each velocity once: |dp| <= 2 kicks * steps * eps * (m v) per body.
    CHECK(r.momentum_error <= 4.0 * double(r.steps) * eps);
    // Velocity Verlet on a harmonic spring conserves the shadow energy
    // H~ = KE + (k x^2/2)(1 - (omega dt)^2/4); starting at x = 0, E - E0 peaks at full compression
    // at E0 (omega dt)^2 / 4 (second order). 10% covers the O((omega dt)^4) terms and the fact that
    // the sampled steps straddle the peak.
    const double expected = r.omega_dt * r.omega_dt / 4;
    INFO("steps per contact " << n << ": max energy error " << r.max_energy_error << ", expected "
                              << expected);
    CHECK(r.max_energy_error == dem_test::within(expected, 0.10));
    // Once apart, the kinetic energy is back to within the in-contact excursion.
    CHECK(r.final_energy_error <= expected);
    err.push_back(r.max_energy_error);
  }
  // Measured order of the error under halving of dt: 2 within 0.1.
  for (std::size_t k = 0; k + 1 < err.size(); ++k)
    CHECK(std::log2(err[k] / err[k + 1]) == dem_test::within(2.0, 0.05));
}

// Scene: 3000 spheres on a jittered lattice with random velocities and spins, frictional linear
// springs with damping, walls of glued particles absent. Claim: 1 and 2 threads give bit-identical
// positions after 1000 steps (fixed-order reductions, no atomics).
struct DenseRun {
  bool zero_lanes = true;          // false: the pair stage forgets its zero lanes every step
  bool pick_sparse = true;         // false: every block with an entry in range is evaluated whole
  std::size_t zero_to_active = 0;  // entries known zero at one step (kept) and in range at the next
  std::size_t zero_lane_steps = 0; // sum over steps of the entries known zero
  std::size_t sparse_block_steps =
      0;                       // sum over steps of the blocks picked from (1..W/2-1 in range)
  int keep_channels_every = 1; // the steps s with s % keep_channels_every == 0 keep channel forces
  int steps = 1000;            // of the run
  std::vector<double> channel_forces;   // with several channels: all of them at every 140th step
  bool unkept_channels_refused = false; // for_each_interaction threw after a step keeping none
  // Fixed widths of the threads' ranges, the step s taking splits[s % size] (empty: the threads'
  // measured speeds); split_seen: thread 0's share of the pair stage's blocks in the last step,
  // as the threads recorded them, and split_blocks: the blocks that step had.
  std::vector<std::vector<double>> splits;
  double split_seen = 0, split_blocks = 0;
  // The prune margin as a fraction of the skin (negative: the engine's default); what the run
  // did: prunes, rebuilds, and the sums over steps of the pruned pairs and of the candidates.
  double prune_of_skin = -1;
  bool implicit = false;        // lubrication by backward Euler
  bool prefetch_always = false; // Engine::prefetch_from_particles = 0 (its default: none here)
  std::int64_t prunes = 0, rebuilds = 0;
  std::size_t pair_steps = 0, candidate_steps = 0;
};

using test::dense_lubricated, test::dense_springs;

template <class T, class Model = LinearSpring<T>>
Particles<T> dense_run(int threads, DenseRun* run = nullptr, Model model = dense_springs<T>()) {
  omp_set_num_threads(threads);
  Engine<T, Model> e(model);
  test::dense_start(e);
  if (run) e.pair_forces.pick_sparse = e.plane_forces.pick_sparse = run->pick_sparse;
  if (run && run->prune_of_skin >= 0) e.prune_margin_of_skin = T(run->prune_of_skin);
  if (run && run->prefetch_always) e.prefetch_from_particles = 0;
  if constexpr (LinearDamping<Model>)
    if (run && run->implicit) e.damping_scheme = DampingScheme::backward_euler;
  const auto fix_split = [&](int s) {
    if (run && !run->splits.empty())
      for (auto* split : {&e.particle_shares, &e.pair_shares})
        split->fix(run->splits[std::size_t(s) % run->splits.size()]);
  };
  fix_split(0);
  e.setup();
  constexpr unsigned W = unsigned(xsimd::batch<T>::size);
  for (int s = 0; s < (run ? run->steps : 1000); ++s) {
    if (run && !run->zero_lanes) e.pair_forces.forget_zeros(), e.plane_forces.forget_zeros();
    if (run) e.keep_channel_forces(s % run->keep_channels_every == 0);
    const auto before = e.pair_forces.zero_lanes;
    const auto generation = e.neighbors.pairs.generation;
    fix_split(s);
    e.step();
    if (!run) continue;
    if (!run->splits.empty()) { // fixed shares for 2 threads: what each thread took
      const double b0 = e.pair_shares.recorded_items(0), b1 = e.pair_shares.recorded_items(1);
      run->split_seen = b0 / (b0 + b1), run->split_blocks = b0 + b1;
    }
    run->pair_steps += e.neighbors.pairs.size();
    run->candidate_steps += e.neighbors.candidate_count();
    run->prunes = e.neighbors.prune_count(), run->rebuilds = e.neighbors.rebuild_count();
    if constexpr (Model::channels > 1) {
      if (s % 140 == 0)
        for (const auto& f :
             {e.pair_forces.channels.fx, e.pair_forces.channels.fy, e.pair_forces.channels.fz})
          for (const auto& channel : f)
            run->channel_forces.insert(run->channel_forces.end(), channel.begin(), channel.end());
      if (s % run->keep_channels_every != 0) try {
          for_each_interaction(e, [](const auto&) {});
        } catch (const std::logic_error&) {
          run->unkept_channels_refused = true;
        }
    }
    const auto& now = e.pair_forces.zero_lanes;
    if (generation == e.neighbors.pairs.generation && before.size() == now.size())
      for (std::size_t b = 0; b < now.size(); ++b)
        run->zero_to_active += std::size_t(std::popcount(before[b] & ~now[b]));
    for (const auto zero : now) {
      const auto in_range = W - unsigned(std::popcount(zero));
      run->zero_lane_steps += W - in_range;
      run->sparse_block_steps += in_range > 0 && in_range < W / 2;
    }
  }
  omp_set_num_threads(2);
  return e.particles;
}

// The same particles in the same slots with the same positions, x velocities and z spins, bit
// for bit.
template <class T>
void check_bit_identical(const Particles<T>& a, const Particles<T>& b) {
  REQUIRE(a.size() == b.size());
  CHECK(a.id == b.id);
  CHECK(a.x == b.x);
  CHECK(a.y == b.y);
  CHECK(a.z == b.z);
  CHECK(a.vx == b.vx);
  CHECK(a.wz == b.wz);
}

// Power: the 2-thread run pruned and rebuilt its lists (both run on all threads).
TEST_CASE_TEMPLATE("1 and 2 threads give bit-identical positions after 1000 steps", T, float,
                   double) {
  DenseRun two;
  check_bit_identical(dense_run<T>(1), dense_run<T>(2, &two));
  CHECK(two.prunes >= 3);
  CHECK(two.rebuilds >= 2);
}

// The same scene with the threads' ranges fixed far from equal, both ways, and switching between
// the two at every step, so that the entries and particles near the boundary change threads
// between evaluations (the drift, the pair stage with its zero lanes and queued batches, and the
// force sum; by default the ranges follow the threads' measured speeds, which differ from run to
// run). Claim: the split changes nothing, bit for bit. Power: the runs used those splits (a team
// of another size would have refused the fixed shares).
TEST_CASE_TEMPLATE("a skewed split between 2 threads gives bit-identical positions", T, float,
                   double) {
  const auto one = dense_run<T>(1);
  const std::vector<double> mostly_0{0.85, 0.15}, mostly_1{0.1, 0.9};
  using Splits = std::vector<std::vector<double>>;
  for (const auto& splits : {Splits{mostly_0}, Splits{mostly_1}, Splits{mostly_0, mostly_1}}) {
    DenseRun skewed;
    skewed.splits = splits;
    check_bit_identical(one, dense_run<T>(2, &skewed));
    // Thread 0 took its share of the blocks, to within one block (the range bound is rounded).
    CHECK(std::abs(skewed.split_seen - splits[999 % splits.size()][0]) <=
          1.0 / skewed.split_blocks);
  }
}

// The dense scene with the pair stage prefetching side b's positions ahead of its screen and the
// queued entries' kinematics (on from 0 particles; the default starts at 32768, past this scene),
// on 2 threads. Claim: a prefetch is a
// hint, so the trajectories are bit-identical to the run without; under the sanitizers (this test
// is in their subsets) the prefetch reads no list index out of bounds near the list's end.
TEST_CASE_TEMPLATE("prefetching side b changes nothing", T, float, double) {
  DenseRun with, without;
  with.prefetch_always = true, with.steps = without.steps = 300;
  check_bit_identical(dense_run<T>(2, &without), dense_run<T>(2, &with));
}

// core/parallel.hpp. Claim: with one thread available, or `parallel` false, the body runs once
// as a plain call on the calling thread (nesting level 0: no region, where libgomp's team of one
// would be level 1 and pay the team's barrier), which sees a team of one (thread 0 of 1), and an
// orphaned `omp for` inside takes every iteration once; with 2 threads it runs on every thread of
// the team at level 1, and the `omp for` splits the iterations among them, each once. Called by
// one thread of a team of 2 (in a `single`, nesting off), it opens a region of its own, a team of
// one at level 2, whose `omp for` again takes every iteration (bound to the caller's team, it
// would take half, or wait at a barrier the other thread never reaches). Exact counts.
TEST_CASE("on_threads runs a team of one as a plain call") {
  const int before = omp_get_max_threads(), levels_before = omp_get_max_active_levels();
  struct Seen {
    int bodies = 0, team_size = 0, level_sum = 0;
    std::vector<int> visits = std::vector<int>(100, 0);
  };
  const auto run = [](bool parallel) {
    Seen seen;
    on_threads(
        [&] {
#pragma omp critical(test_on_threads)
          ++seen.bodies, seen.team_size = omp_get_num_threads(), seen.level_sum += omp_get_level();
#pragma omp for schedule(static)
          for (std::size_t i = 0; i < seen.visits.size(); ++i)
            ++seen.visits[i]; // each iteration on one thread
        },
        parallel);
    return seen;
  };
  const auto check_each_once = [](const Seen& seen) {
    for (const int v : seen.visits)
      CHECK(v == 1);
  };
  for (const int threads : {1, 2})
    for (const bool parallel : {true, false}) {
      CAPTURE(threads);
      CAPTURE(parallel);
      omp_set_num_threads(threads);
      const Seen seen = run(parallel);
      if (threads > 1 && parallel) {
        CHECK(seen.bodies == seen.team_size);
        CHECK(seen.level_sum == seen.team_size);
      } else {
        CHECK(seen.bodies == 1);
        CHECK(seen.team_size == 1);
        CHECK(seen.level_sum == 0);
      }
      check_each_once(seen);
    }
  omp_set_max_active_levels(1);
  Seen nested;
  int outer_team = 0;
#pragma omp parallel num_threads(2)
#pragma omp single
  {
    outer_team = omp_get_num_threads();
    nested = run(true);
  }
  CHECK(outer_team == 2);
  CHECK(nested.bodies == 1);
  CHECK(nested.team_size == 1);
  CHECK(nested.level_sum == 2);
  check_each_once(nested);
  omp_set_max_active_levels(levels_before);
  omp_set_num_threads(before);
}

// Two threads, the second `slow` times slower per item (times fed as items x cost: no clock).
// Claim: the shares converge to the speeds' ratio, thread 0 taking s0 = slow/(1 + slow). Each
// rebalance sets w <- (w + t)/(1 + sum t) towards the shares t the times imply (exact here: a
// thread's speed is items / seconds = 1 / cost), so the distance to the fixed point w = t / sum t
// shrinks by 1/(1 + sum t) <= 1/2 per pass: from <= 0.5 to <= 0.5^31 = 5e-10 after 30 passes;
// 1e-8 leaves room for rounding. One pass from 0.5 at slow = 2 gives (0.5 + 2/3)/2 = 7/12 (the
// halfway move). A thread 1e4 times slower is held at t1 = min_share/2 = 0.025 before the
// renormalising: thread 0 then takes s0/(s0 + 0.025).
TEST_CASE("thread shares follow the threads' speeds") {
  for (const double slow : {1.0, 2.0, 1e4}) {
    ThreadShares shares;
    shares.rebalance(2);
    const std::size_t n = 1000000;
    for (int pass = 0; pass < 30; ++pass) {
      for (int t = 0; t < 2; ++t) {
        const auto [first, last] = shares.range(n, t, 2);
        shares.record(t, 2, last - first, double(last - first) * (t == 1 ? slow : 1.0));
      }
      shares.rebalance(2);
      if (pass == 0 && slow == 2.0) CHECK(shares.bounds()[1] == dem_test::within(7.0 / 12, 1e-8));
    }
    const double s0 = slow / (1 + slow), t1 = std::max(1 / (1 + slow), ThreadShares::min_share / 2);
    CHECK(shares.bounds()[1] == dem_test::within(s0 / (s0 + t1), 1e-8));
    // Every item once, in two contiguous ranges, also for fewer items than threads.
    for (const std::size_t items : {0, 1, 2, 3, 7, 1000}) {
      const auto [a0, a1] = shares.range(items, 0, 2);
      const auto [b0, b1] = shares.range(items, 1, 2);
      CHECK((a0 == 0 && a0 <= a1 && a1 == b0 && b0 <= b1 && b1 == items));
    }
    // Another thread count starts from equal shares.
    shares.rebalance(3);
    for (int t = 0; t < 3; ++t)
      CHECK(shares.range(9, t, 3) == std::pair<std::size_t, std::size_t>(3 * t, 3 * t + 3));
  }
  // Fixed shares: refused with a width <= 0, and for another thread count than theirs.
  ThreadShares fixed;
  CHECK_THROWS_AS(fixed.fix(std::vector{0.5, 0.0}), std::invalid_argument);
  fixed.fix(std::vector{0.7, 0.3});
  fixed.rebalance(2);
  CHECK(fixed.bounds()[1] == dem_test::within(0.7, 1e-12));
  CHECK_THROWS_AS(fixed.rebalance(3), std::logic_error);
}

// The same scene with and without the pair stage's zero lanes (an entry out of range at two
// evaluations in a row of one list stores nothing the second time). Claim: skipping those stores
// changes nothing, bit for bit. Power: entries were skipped, and some went from skipped to in
// range within one list (the lane must then be cleared and the entry evaluated).
TEST_CASE_TEMPLATE("the zero-lane skip gives bit-identical trajectories", T, float, double) {
  DenseRun with, without;
  without.zero_lanes = false;
  const auto a = dense_run<T>(1, &with), b = dense_run<T>(1, &without);
  CHECK(with.zero_lane_steps > 100000);
  CHECK(with.zero_to_active > 100);
  CHECK(without.zero_to_active == 0);
  check_bit_identical(a, b);
}

// The same scenes, dry and lubricated, with the pair list not pruned, pruned with a quarter of the
// skin as margin and with a twentieth (a prune every few steps; a quarter is the default).
// Claim: pruning changes nothing, bit for bit (a candidate left out stays beyond the range until
// the next prune, its history zero; the pruned list keeps the candidates' order, so each sum
// adds the same non-zero terms in the same order), with lubrication explicit and by
// backward Euler (300 steps: the solve is dear). Power: the runs pruned and rebuilt (the history
// crosses both), and the pruned lists held fewer pairs than the candidates.
template <class T, class Model>
void check_pruning(Model model, bool implicit = false) {
  DenseRun off, quarter, twentieth;
  off.prune_of_skin = 0, quarter.prune_of_skin = 0.25, twentieth.prune_of_skin = 0.05;
  for (auto* run : {&off, &quarter, &twentieth})
    run->implicit = implicit, run->steps = implicit ? 300 : run->steps;
  const auto a = dense_run<T>(1, &off, model);
  for (auto* run : {&quarter, &twentieth}) {
    check_bit_identical(a, dense_run<T>(1, run, model));
    CHECK(run->prunes >= 3);
    CHECK(run->rebuilds >= 2);
    CHECK(run->pair_steps < run->candidate_steps);
  }
  CHECK(twentieth.prunes > quarter.prunes);
  CHECK(off.prunes == 0);
  CHECK(off.pair_steps == off.candidate_steps);
}
TEST_CASE_TEMPLATE("a pruned pair list gives bit-identical trajectories", T, float, double) {
  check_pruning<T>(dense_springs<T>());
  check_pruning<T>(dense_lubricated<T>());
  // The backward-Euler solve runs on the pruned list too (its pass takes the entries past the
  // last full block as a padded SIMD batch, like the pair stage: the list's end moves at every
  // prune, and a scalar pass there contracted multiply-adds differently in float).
  check_pruning<T>(dense_lubricated<T>(), true);
}

// The lubricated scene with the channel forces kept at every step and at every 7th only (a step
// keeping none stores no contact/viscous split; the records the sum reads are the same), 300
// steps (short: this test also runs under the sanitizers). Claim: the same trajectories, and at
// the steps both keep them (0, 140, 280) the same channel forces, bit for bit; after a step
// keeping none, for_each_interaction refuses instead of reading stale forces.
TEST_CASE_TEMPLATE("channel forces kept only where asked change nothing", T, float, double) {
  DenseRun every, some;
  every.steps = some.steps = 300;
  some.keep_channels_every = 7;
  const auto a = dense_run<T>(1, &every, dense_lubricated<T>()),
             b = dense_run<T>(1, &some, dense_lubricated<T>());
  check_bit_identical(a, b);
  CHECK(!every.channel_forces.empty());
  CHECK(every.channel_forces == some.channel_forces);
  CHECK(!every.unkept_channels_refused);
  CHECK(some.unkept_channels_refused);
}

// The same scene with the in-range entries of sparse blocks evaluated in picked batches and with
// every such block evaluated whole. Claim: each lane's arithmetic is its own, so the batch an
// entry is evaluated in changes nothing, bit for bit. Power: sparse blocks occurred.
TEST_CASE_TEMPLATE("picked batches give bit-identical trajectories", T, float, double) {
  DenseRun picked, whole;
  whole.pick_sparse = false;
  const auto a = dense_run<T>(1, &picked), b = dense_run<T>(1, &whole);
  CHECK(picked.sparse_block_steps > 10000);
  check_bit_identical(a, b);
}
