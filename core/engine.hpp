#pragma once
// The step loop, written once for any force model: velocity-Verlet translation and rotation of
// free particles, rigid translation of wall bodies, the pair and plane stages, and the per-particle
// reduction in a fixed order (no atomics; bit-identical for any thread count). A model's linear
// damping part (lubrication) is integrated within the kicks, explicitly or by backward Euler.
// Optionally the far field (pairs beyond a far gap: lubrication only) is evaluated every few steps
// and held in between, in shells held the longer the wider their gaps (multiple time stepping;
// far_field).
#include "core/bodies.hpp"
#include "core/far_shell.hpp"
#include "core/implicit_damping.hpp"
#include "core/pair_stage.hpp"
#include "core/parallel.hpp"
#include "core/validate.hpp"
#include <algorithm>

namespace dem {

template <std::floating_point T, PairModel Model>
class Engine {
public:
  using real = T;
  using model_type = Model;
  static constexpr int channels = Model::channels;

  Particles<T> particles;
  Box<T> box;
  Bodies<T> bodies;
  std::vector<Plane<T>> planes;
  Model model;
  std::array<T, 3> gravity{0, 0, 0}; // m/s^2, on free particles
  T dt = T(1e-6);                    // s
  T skin = T(-1);                    // m; negative = 0.2 <d> at setup
  // How far past the model's range the pruned pair list reaches (NeighborList, pruning), as a
  // fraction of the skin; 0 (or >= 1): no pruning, the pair list is the skin's. The default is
  // the fastest in the sheared cell of issue 5 (its walls move the particles fast, and a small
  // margin prunes every few steps); a quiet layer runs ~8% faster at 0.1 (BENCHMARKS.md,
  // session 13).
  T prune_margin_of_skin = T(0.25);
  // The far field (NeighborList, far field; multiple time stepping, Streett, Tildesley & Saville
  // 1978: the slow force held between its evaluations, not given as impulses as in r-RESPA,
  // Tuckerman, Berne & Martyna 1992), in shells of increasing gap: shell s holds the pairs at gaps
  // beyond its gap + the prune margin at the last prune (they stay beyond its gap until the next)
  // and within the next shell's; they are evaluated at every every-th force evaluation, and at
  // the first after each rebuild or prune (whose far lists are new), and their forces are held in
  // between; the other pairs every step. Held forces lag the velocities they damp by up to
  // (every - 1) dt: the first gap >= 0 keeps contacts and the stiffest lubrication (the near
  // gaps) in every step, and a wider gap's pairs, softer (a longer explicit limit), can be held
  // longer (shear_cell's far_field_shells). Needs pruning and the explicit scheme. Empty: off.
  std::vector<FarShell<T>> far_field;
  // Per shell, force evaluations on its present far forces (checkpoints keep them).
  std::vector<std::int64_t> far_age;
  double time = 0; // s
  std::int64_t step_count = 0;
  Path path = Path::simd; // scalar: the reference path, for checks
  // From this many particles on, the pair stage prefetches side b's positions ahead of its screen
  // and the kinematics of the entries it queues (core/pair_stage.hpp, prefetch_side_b and
  // prefetch_kinematics): dry, 1 thread, N = 1e6 109 -> 83 ms per step, 64000 -5..-18%; at
  // N <= 8000, where the particles sit in cache, the prefetches cost 0-3% (BENCHMARKS.md
  // session 22). 0: always. The forces do not depend on it.
  std::size_t prefetch_from_particles = 32768;
  DampingScheme damping_scheme = DampingScheme::explicit_verlet;
  ImplicitDamping<T, Model::needs_rotation> implicit; // its tolerance; the last solve's counts

  // How the threads divide the particle passes (drift, force sum) and the pair stage: contiguous
  // ranges balanced by each thread's measured speed (core/thread_shares.hpp). Results do not
  // depend on them.
  ThreadShares particle_shares, pair_shares;

  NeighborList<T> neighbors;
  using Forces = InteractionForces<T, channels, Model::needs_rotation>;
  Forces pair_forces, plane_forces;
  // Per shell, of its far list (neighbors.far_pairs) at its last evaluation: one channel's forces
  // (sole_channel, set up from the model's channel_beyond), so the records are also the channel
  // forces a measurement reads.
  std::vector<Forces> far_forces;
  // Whether the next force evaluations keep each channel's force per interaction, which the
  // stress of each channel and for_each_interaction read (on by default): a step whose forces
  // nobody reads per channel can skip them (ChannelSplit::keep). One channel: nothing to keep.
  void keep_channel_forces(bool on) {
    if constexpr (channels > 1) pair_forces.channels.keep = plane_forces.channels.keep = on;
  }

  explicit Engine(Model m) : model(std::move(m)) {}

  // Validates the state, builds the lists and computes the forces of the first half-kick. A
  // restored engine (`restored`: particles, forces, bodies and lists read from a checkpoint) keeps
  // its lists and forces, so it continues exactly as the run that wrote the checkpoint.
  void setup(bool restored = false) {
    validate_state(particles, box);
    for (std::size_t k = 0; k < particles.size(); ++k)
      if (particles.body[k] != free_body &&
          (particles.body[k] < 0 || std::size_t(particles.body[k]) >= bodies.size()))
        throw InputError(fmt::format("particle {}: body = {}; allowed: -1 (free) or 0..{}",
                                     particles.id[k], particles.body[k], bodies.size() - 1));
    if (!(dt > 0) || !std::isfinite(dt)) reject("dt", dt, "finite dt > 0 (s)");
    if (skin < 0) {
      T mean_r = 0;
      for (auto r : particles.radius)
        mean_r += r;
      skin = particles.size() ? T(0.4) * mean_r / T(particles.size()) : T(0);
    }
    if (damping_scheme == DampingScheme::backward_euler && !LinearDamping<Model>)
      throw InputError("damping_scheme = backward_euler: this model has no linear damping part; "
                       "allowed: explicit_verlet");
    implicit.path = path;
    pair_forces.keep_damping = plane_forces.keep_damping =
        damping_scheme == DampingScheme::backward_euler;
    implicit.terms_changed();
    if (!(prune_margin_of_skin >= 0) || !std::isfinite(prune_margin_of_skin))
      reject("prune_margin_of_skin", prune_margin_of_skin, "finite, >= 0 (0 or >= 1: no pruning)");
    setup_far_field();
    std::vector<T> far_gaps;
    for (const auto& shell : far_field)
      far_gaps.push_back(shell.gap);
    neighbors.configure(model.max_gap(), skin, model.material_count(), prune_margin_of_skin * skin,
                        planes, far_gaps);
    plane_arrays_ = PlaneArrays<T>(planes);
    find_body_particles();
    if (restored) {
      // The restored forces are the last evaluation's (the measurements read them), but the
      // pair stage's zero lanes are not in the checkpoint: a new generation, so they start
      // afresh and the next evaluation stores every entry (InteractionForces::track_zeros).
      neighbors.pairs.changed(), neighbors.planes.changed();
      for (auto& far : neighbors.far_pairs)
        far.changed();
      // The restored far forces are the present ones (far_age tells when they are due), and
      // their sums per particle follow from them exactly; without them, the next force
      // evaluation makes them.
      bool all_held = far_listed();
      for (std::size_t s = 0; all_held && s < far_field.size(); ++s)
        all_held = far_forces[s].size() == neighbors.far_pairs[s].size();
      if (all_held) {
        for (std::size_t s = 0; s < far_field.size(); ++s) {
          sum_shell(s);
          held_[s].generation = neighbors.far_pairs[s].generation;
        }
        sum_far_field();
      }
      // The next half-kick solves with the checkpoint's damping terms: they must be there.
      if (implicit_damping() && (pair_forces.damping.cn.size() != neighbors.pairs.size() ||
                                 plane_forces.damping.cn.size() != neighbors.planes.size()))
        throw InputError("the checkpoint has no damping terms for its lists (written by the "
                         "explicit scheme); allowed: restore it with the scheme that wrote it");
      return;
    }
    sync_body_particles();
    rebuild_lists();
    compute_forces();
  }

  // Sorts the particles by cell and rebuilds the pair and plane lists (NeighborList::rebuild),
  // then finds the glued particles again in their new slots.
  void rebuild_lists() {
    neighbors.rebuild(particles, box, planes);
    find_body_particles();
  }

  // One velocity-Verlet step. Under the explicit scheme the first half-kick, the drift and the
  // skin check are one pass over the particles, and the second half-kick rides on the force sum:
  // the same arithmetic as separate passes (bit-identical), with fewer passes over memory and
  // fewer parallel regions.
  void step() {
    const T h = dt / 2;
    auto& p = particles;
    if (implicit_damping()) implicit_kick(h);
    kick_bodies(h);
    for (auto& b : bodies)
      for (int a = 0; a < 3; ++a)
        b.displacement[a] += dt * b.velocity[a];
    const bool kick_here = !implicit_damping();
    const T kick_h = kick_here ? h : T(0);
    // The particles' displacements since the last rebuild and since the last prune.
    typename NeighborList<T>::Displacements moved;
    particle_shares.rebalance(omp_get_max_threads());
    on_threads([&] {
      const auto mine = particle_shares.mine(p.size());
      kick_and_drift(p, bodies, kick_h, dt, mine.first, mine.last);
      const auto mine_moved = neighbors.displacements(p, mine.first, mine.last);
      particle_shares.done(mine);
#pragma omp critical(dem_displacements)
      moved.merge(mine_moved); // min and max: exact in any order
    });
    switch (neighbors.upkeep(p, box, moved)) {
    case NeighborList<T>::Upkeep::rebuild:
      rebuild_lists();
      break;
    case NeighborList<T>::Upkeep::prune:
      neighbors.prune(p, box);
      break;
    case NeighborList<T>::Upkeep::none:
      break;
    }
    compute_forces(kick_here ? h : T(0));
    if (implicit_damping()) implicit_kick(h);
    kick_bodies(h);
    if (implicit_damping()) store_damping_of_kick();
    sync_body_particles();
    time += dt;
    ++step_count;
  }

  void run(std::int64_t steps) {
    for (std::int64_t s = 0; s < steps; ++s)
      step();
  }

  // Forces and torques on every particle and the summed force on every body; with kick_h > 0
  // each free particle is then half-kicked by kick_h (explicit scheme, the step's second kick).
  void compute_forces(T kick_h = 0) {
    auto& p = particles;
    pair_shares.rebalance(omp_get_max_threads());
    evaluate_pairs_on(path, neighbors.pairs, pair_forces, &pair_shares);
    evaluate_pairs_on(path, neighbors.planes, plane_forces, nullptr);
    const bool far = far_listed();
    if (far) update_far_field();
    const Twist<T>& far_sum = far_total();
    implicit.terms_changed();
    on_threads([&] {
      const auto mine = particle_shares.mine(p.size());
      // Tiles of particles: each particle's sum (its own number of entries), then the tile's
      // gravity and half-kick as branch-free loops that GCC vectorises, while the tile's forces
      // are still in L1 (a per-particle branch to the kick ran scalar).
      constexpr std::size_t tile = 64;
      for (std::size_t first = mine.first; first < mine.last; first += tile) {
        const std::size_t last = std::min(first + tile, mine.last);
        for (std::size_t k = first; k < last; ++k) {
          T f[3], t[3];
          sum_on_particle(k, p.radius[k], neighbors, pair_forces, plane_forces, f, t);
          if (far)
            for (int a = 0; a < 3; ++a)
              f[a] += far_sum.c[std::size_t(a)][k], t[a] += far_sum.c[std::size_t(3 + a)][k];
          p.fx[k] = f[0], p.fy[k] = f[1], p.fz[k] = f[2];
          p.tx[k] = t[0], p.ty[k] = t[1], p.tz[k] = t[2];
        }
        gravity_and_kick(p, gravity, kick_h, first, last);
      }
      particle_shares.done(mine);
    });
    sum_body_forces();
  }

  // Every array a checkpoint needs beyond particles and bodies: the lists with their history,
  // under backward Euler the damping terms the next half-kick solves with, the far forces
  // held for the next steps (their records, which are also their channel forces), one list and
  // one record array per shell (a restore sizes them first: resize_far_state), and the last
  // evaluation's pair and plane forces (records, and each channel's where they were kept), which
  // the measurements of a restored engine read before its first step (a run restored at its end).
  template <class F>
  void for_each_state_array(F&& f) {
    neighbors.for_each_array(f);
    pair_forces.damping.for_each_array(f), plane_forces.damping.for_each_array(f);
    for (auto& forces : far_forces)
      f(forces.record);
    for (Forces* forces : {&pair_forces, &plane_forces})
      f(forces->record), forces->channels.for_each_array(f);
  }
  // Sizes the far lists and forces for the shells of far_field (before a restore fills them).
  void resize_far_state() {
    neighbors.far_pairs.resize(far_field.size()), far_forces.resize(far_field.size());
  }
  // Why a far field cannot run with the present model, prune margin and scheme (none: it can).
  FarFieldBlock far_field_block() const {
    if (!(model.max_gap() > 0)) return FarFieldBlock::contact_only;
    if (implicit_damping()) return FarFieldBlock::implicit;
    if (!(prune_margin_of_skin > 0 && prune_margin_of_skin < 1)) return FarFieldBlock::unpruned;
    return FarFieldBlock::none;
  }

private:
  // The pair stage on a list of sphere pairs (with `shares`: how the threads divide it) or, with
  // none, on the plane list.
  void evaluate_pairs_on(Path which, Interactions<T>& list, Forces& out, ThreadShares* shares) {
    if (shares) {
      const bool prefetch = particles.size() >= prefetch_from_particles;
      if (which == Path::simd)
        evaluate_pairs<Path::simd>(model, particles, box, list, out, dt, shares, prefetch);
      else
        evaluate_pairs<Path::scalar>(model, particles, box, list, out, dt, shares, prefetch);
    } else {
      if (which == Path::simd)
        evaluate_planes<Path::simd>(model, particles, plane_arrays_, list, out, dt);
      else
        evaluate_planes<Path::scalar>(model, particles, plane_arrays_, list, out, dt);
    }
  }

  // Checks the far field's shells, and sets up their held state (far_age, far_forces).
  void setup_far_field() {
    const std::size_t shells = far_field.size();
    // One held state per shell (none without a far field): a checkpoint writes them all.
    far_forces.resize(shells), far_age.resize(shells, 0), held_.resize(shells);
    if (shells == 0) return;
    if (shells > NeighborList<T>::max_far_shells)
      throw InputError(fmt::format("{} far shells; allowed: at most {}", shells,
                                   NeighborList<T>::max_far_shells));
    switch (far_field_block()) {
    case FarFieldBlock::none:
      break;
    case FarFieldBlock::contact_only:
      throw InputError("far_field: the model acts only in contact (no far field); allowed: no "
                       "far field");
    case FarFieldBlock::implicit:
      throw InputError("the far field with damping_scheme = backward_euler; allowed: no far "
                       "field, or explicit_verlet");
    case FarFieldBlock::unpruned:
      throw InputError(fmt::format("the far field needs a pruned pair list; "
                                   "prune_margin_of_skin = {}, allowed: 0 < it < 1",
                                   prune_margin_of_skin));
    }
    const auto shell_name = [&](std::size_t s) { return fmt::format("far_field[{}]", s); };
    for (std::size_t s = 0; s < shells; ++s) {
      const auto [gap, every] = far_field[s];
      const std::string name = shell_name(s);
      if (every < 1) reject(name + ".every", every, "an integer >= 1");
      // A far pair carries no history and its held force is one channel's: beyond the gap one
      // force acts, without history (the model's channel_beyond; 0: Hertz-Mindlin and the linear
      // spring act only in contact), and it should be damping (lubrication), whose lag the hold's
      // limit bounds.
      const T below = s ? far_field[s - 1].gap : T(0);
      if (!(s ? gap > below : gap >= 0) || !(gap < model.max_gap()))
        throw InputError(fmt::format(
            "{}.gap = {} m; allowed: {} < the model's range {} m", name, gap,
            s ? fmt::format("{}.gap = {} m < gap", shell_name(s - 1), below) : "0 <= gap",
            model.max_gap()));
      // The one channel acting there: as the model names it, or a one-channel model's own.
      int sole_channel = -1;
      if constexpr (NamesChannelBeyondGap<Model>)
        sole_channel = model.channel_beyond(gap);
      else if constexpr (channels == 1 && !Model::has_history)
        sole_channel = 0;
      else
        throw InputError(fmt::format("{}: the model does not name the one channel acting beyond "
                                     "a gap (channel_beyond); allowed: no far field",
                                     name));
      if (sole_channel < 0)
        throw InputError(fmt::format("{}.gap = {} m: beyond it the model's forces are not one "
                                     "channel without history; allowed: a far gap beyond the "
                                     "range of all forces but one, which keeps no history",
                                     name, gap));
      far_forces[s].sole_channel = sole_channel;
      if constexpr (channels > 1) far_forces[s].channels.keep = false;
    }
  }

  // Whether there are far lists for the present particles (a far field, and lists built for
  // them: a checkpoint restored with another far setting has its lists rebuilt at the next step).
  bool far_listed() const {
    const auto& far = neighbors.far_pairs;
    return neighbors.far_field() && far.size() == far_field.size() &&
           std::all_of(far.begin(), far.end(),
                       [&](const auto& l) { return l.first.size() == particles.size() + 1; });
  }
  // Each shell's far forces, evaluated when due (see far_field) and summed per particle into its
  // sum, and with several shells their sums into far_sum_ (far_total). They are one channel's
  // (far_forces[s].sole_channel): the measurements of a step read each channel's force from the
  // records, whichever step evaluated them.
  void update_far_field() {
    bool evaluated = false;
    for (std::size_t s = 0; s < far_field.size(); ++s) {
      const auto& far = neighbors.far_pairs[s];
      auto& held = held_[s];
      if (far.generation == held.generation && far_age[s] < far_field[s].every) {
        ++far_age[s];
        continue;
      }
      held.shares.rebalance(omp_get_max_threads());
      evaluate_pairs_on(path, neighbors.far_pairs[s], far_forces[s], &held.shares);
      sum_shell(s);
      held.generation = far.generation, far_age[s] = 1, evaluated = true;
    }
    if (evaluated) sum_far_field();
  }
  // Shell s's sum per particle from its far forces, in list order (a fixed order).
  void sum_shell(std::size_t s) {
    const auto& p = particles;
    auto& sum = held_[s].sum;
    if (sum.c[0].size() != p.size()) sum.reset(p.size());
    parallel_for(p.size(), [&](std::size_t k) {
      T f[3], t[3];
      sum_on_lists(
          k, p.radius[k], f, t,
          Summed<T, channels, Model::needs_rotation>{neighbors.far_pairs[s], far_forces[s]});
      for (int a = 0; a < 3; ++a)
        sum.c[std::size_t(a)][k] = f[a], sum.c[std::size_t(3 + a)][k] = t[a];
    });
  }
  // far_sum_: the shells' sums added in shell order (a fixed order); one shell's is its own. It is
  // added afresh when any shell changed: updating it by the change would not be exact, and this
  // pass is ~2% of a step of four shells (perf, bench far_shells at N = 6400; fusing it with the
  // shells' sums into one pass over the particles made the two 2.3x slower, 15% of the step).
  void sum_far_field() {
    if (held_.size() < 2) return;
    const std::size_t n = particles.size();
    if (far_sum_.c[0].size() != n) far_sum_.reset(n);
    on_threads([&] {
      for (std::size_t a = 0; a < 6; ++a) {
        T* __restrict to = far_sum_.c[a].data();
        const T* __restrict first = held_[0].sum.c[a].data();
#pragma omp for schedule(static) nowait
        for (std::size_t k = 0; k < n; ++k) {
          T v = first[k];
          for (std::size_t s = 1; s < held_.size(); ++s)
            v += held_[s].sum.c[a][k];
          to[k] = v;
        }
      }
    });
  }
  // The far forces and torques summed per particle (forces, then torques).
  const Twist<T>& far_total() const { return held_.size() == 1 ? held_[0].sum : far_sum_; }

  bool implicit_damping() const {
    return LinearDamping<Model> && damping_scheme == DampingScheme::backward_euler;
  }

  // to[a][k] += d.c[a][k]: velocities and spins, or forces and torques (rotation: all six).
  void add_twist(const Twist<T>& d, std::array<std::vector<T>*, 6> to) {
    constexpr int dofs = Model::needs_rotation ? 6 : 3;
    parallel_for(particles.size(), [&](std::size_t k) {
      for (int a = 0; a < dofs; ++a)
        (*to[std::size_t(a)])[k] += d.c[std::size_t(a)][k];
    });
  }

  // The summed force on every body, in storage order of its particles (a fixed order).
  void sum_body_forces() {
    if (bodies.empty()) return;
    auto& p = particles;
    std::vector<double> sum(3 * bodies.size(), 0.0);
    for (auto k : body_particles_) {
      double* b = sum.data() + 3 * std::size_t(p.body[k]);
      b[0] += p.fx[k], b[1] += p.fy[k], b[2] += p.fz[k];
    }
    for (std::size_t b = 0; b < bodies.size(); ++b)
      for (int a = 0; a < 3; ++a)
        bodies[b].force[a] = T(sum[3 * b + std::size_t(a)]);
  }

  // The half-kick by h of particle k if it is free (v += h F / m, w += h T / I), a glued one left
  // as it is. Every value is computed for every particle and selected per lane: a load under a
  // condition kept GCC from vectorising the loops that call it. Those loops are `omp simd`:
  // inlined into the threads' region, the pointers' __restrict is lost, and with 11-18 arrays
  // GCC's run-time alias checks exceed their limit, so without it they ran scalar (BENCHMARKS.md
  // session 26).
  struct FreeKick {
    T *vx, *vy, *vz, *wx, *wy, *wz;
    const T *fx, *fy, *fz, *tx, *ty, *tz, *inv_mass, *inv_inertia;
    const typename Particles<T>::index* body;
    explicit FreeKick(Particles<T>& p)
        : vx(p.vx.data()), vy(p.vy.data()), vz(p.vz.data()), wx(p.wx.data()), wy(p.wy.data()),
          wz(p.wz.data()), fx(p.fx.data()), fy(p.fy.data()), fz(p.fz.data()), tx(p.tx.data()),
          ty(p.ty.data()), tz(p.tz.data()), inv_mass(p.inv_mass.data()),
          inv_inertia(p.inv_inertia.data()), body(p.body.data()) {}
    static T pick(bool free, T moved, T kept) { return free ? moved : kept; }
    bool free(std::size_t k) const { return body[k] == free_body; }
    void operator()(std::size_t k, T h) const {
      const bool on = free(k);
      const T a = h * inv_mass[k], x = vx[k], y = vy[k], z = vz[k];
      const T f0 = fx[k], f1 = fy[k], f2 = fz[k];
      vx[k] = pick(on, x + a * f0, x), vy[k] = pick(on, y + a * f1, y);
      vz[k] = pick(on, z + a * f2, z);
      if constexpr (Model::needs_rotation) {
        const T b = h * inv_inertia[k], u = wx[k], v = wy[k], w = wz[k];
        const T t0 = tx[k], t1 = ty[k], t2 = tz[k];
        wx[k] = pick(on, u + b * t0, u), wy[k] = pick(on, v + b * t1, v);
        wz[k] = pick(on, w + b * t2, w);
      }
    }
  };

  // The first half-kick (by kick_h) and the drift of the particles [begin, end), free ones with
  // their velocity, glued ones with their body's: the free particles' pass is one vectorised
  // loop (with a branch per particle it ran scalar: perf, 7% of the shear run).
  static void kick_and_drift(Particles<T>& p, const Bodies<T>& bodies, T kick_h, T dt,
                             std::size_t begin, std::size_t end) {
    const FreeKick kick(p);
    T *x = p.x.data(), *y = p.y.data(), *z = p.z.data();
#pragma omp simd // distinct arrays: no alias checks
    for (std::size_t k = begin; k < end; ++k) {
      kick(k, kick_h);
      const bool on = kick.free(k);
      const T u = x[k], v = y[k], w = z[k];
      x[k] = FreeKick::pick(on, u + dt * kick.vx[k], u);
      y[k] = FreeKick::pick(on, v + dt * kick.vy[k], v);
      z[k] = FreeKick::pick(on, w + dt * kick.vz[k], w);
    }
    for (std::size_t k = begin; k < end; ++k)
      if (!kick.free(k)) {
        const auto& v = bodies[static_cast<std::size_t>(p.body[k])].velocity;
        x[k] += dt * v[0], y[k] += dt * v[1], z[k] += dt * v[2];
      }
  }

  // Gravity on the free particles of [begin, end), then their half-kick by kick_h (none when 0).
  static void gravity_and_kick(Particles<T>& p, const std::array<T, 3>& gravity, T kick_h,
                               std::size_t begin, std::size_t end) {
    const T g[3] = {gravity[0], gravity[1], gravity[2]}; // copies: no aliasing with the arrays
    const FreeKick kick(p);
    T *fx = p.fx.data(), *fy = p.fy.data(), *fz = p.fz.data();
    const T* mass = p.mass.data();
#pragma omp simd // distinct arrays, as in FreeKick
    for (std::size_t k = begin; k < end; ++k) {
      const bool on = kick.free(k);
      const T m = mass[k], x = fx[k], y = fy[k], z = fz[k];
      fx[k] = FreeKick::pick(on, x + m * g[0], x);
      fy[k] = FreeKick::pick(on, y + m * g[1], y);
      fz[k] = FreeKick::pick(on, z + m * g[2], z);
    }
    if (!(kick_h > 0)) return;
#pragma omp simd // distinct arrays, as in FreeKick
    for (std::size_t k = begin; k < end; ++k)
      kick(k, kick_h);
  }

  // Backward Euler half-kick of the particles: (M + h C) dv = h F (core/implicit_damping.hpp).
  void implicit_kick(T h) {
    auto& p = particles;
    implicit.solve(p, neighbors, pair_forces, plane_forces, h);
    add_twist(implicit.dv, {&p.vx, &p.vy, &p.vz, &p.wx, &p.wy, &p.wz});
  }

  // Half-kick of the free axes of bodies.
  void kick_bodies(T h) {
    for (auto& b : bodies)
      for (int a = 0; a < 3; ++a)
        if (b.free_axis[a])
          b.velocity[a] +=
              h * (b.force[a] + b.external_force[a] - b.damping * b.velocity[a]) / b.mass;
  }

  // After the second half-kick the stored damping forces are those of the velocity it started
  // from; adding -C dv makes them those of the new velocity (core/implicit_damping.hpp), for the
  // next half-kick and for every measurement of the step.
  void store_damping_of_kick() {
    if constexpr (LinearDamping<Model>) {
      auto& p = particles;
      implicit.forces_of(p, neighbors, pair_forces.damping, plane_forces.damping, implicit.dv,
                         correction_);
      constexpr int c = Model::damping_channel;
      // The kick's damping forces join the damping channel (InteractionForces::add).
      pair_forces.add(c, implicit.pair_forces());
      plane_forces.add(c, implicit.plane_forces());
      add_twist(correction_, {&p.fx, &p.fy, &p.fz, &p.tx, &p.ty, &p.tz});
      sum_body_forces();
    }
  }

  // Glued particles move with their body and do not spin.
  void sync_body_particles() {
    auto& p = particles;
    for (auto k : body_particles_) {
      const auto& v = bodies[static_cast<std::size_t>(p.body[k])].velocity;
      p.vx[k] = v[0], p.vy[k] = v[1], p.vz[k] = v[2];
      p.wx[k] = p.wy[k] = p.wz[k] = 0;
    }
  }

  // The storage slots of glued particles, in storage order (after every re-ordering).
  void find_body_particles() {
    body_particles_.clear();
    for (std::size_t k = 0; k < particles.size(); ++k)
      if (particles.body[k] != free_body) body_particles_.push_back(k);
  }

  PlaneArrays<T> plane_arrays_;
  std::vector<std::size_t> body_particles_;
  // Per far shell: how the threads divide its list, the list generation its forces were
  // evaluated on, and its forces summed per particle (forces, then torques).
  struct Held {
    ThreadShares shares;
    std::uint64_t generation = 0;
    Twist<T> sum;
  };
  std::vector<Held> held_;
  Twist<T> far_sum_;    // with several shells, their sums added
  Twist<T> correction_; // damping forces of the last kick's dv, per particle
};

} // namespace dem
