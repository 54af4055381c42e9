#pragma once
// The pair loop, written once. For a block of W interactions it gathers the positions of both
// sides and screens the gaps; entries out of the model's range get zeros (stored once, then
// skipped), the rest get the kinematics, the model and one record per interaction (force, moment,
// half gap) for the per-particle sum. A block with few entries in range queues them, and full
// batches of queued entries are evaluated together. Instantiated with B = T it is the scalar
// reference path, with B = xsimd::batch<T> the SIMD path; the particle stage then sums per
// particle in a fixed order.
#include "core/box.hpp"
#include "core/model.hpp"
#include "core/overwrite.hpp"
#include "core/pair_list.hpp"
#include "core/parallel.hpp"
#include "core/particles.hpp"
#include "core/thread_shares.hpp"
#include <algorithm>
#include <bit>
#include <cmath>
#include <memory>
#include <span>
#include <vector>

namespace dem {

// Per interaction, what an implicit solve of the linear damping part needs (core/model.hpp,
// Damping): its coefficients, the unit normal and the lever arms to the contact point.
template <std::floating_point T>
struct DampingTerms {
  std::vector<T> cn, ct;     // N s/m
  std::vector<T> nx, ny, nz; // unit normal from b to a
  std::vector<T> half_gap;   // m: side k's lever arm to the contact point is r_k + half_gap
  template <class F>
  void for_each_array(F&& f) {
    f(cn), f(ct), f(nx), f(ny), f(nz), f(half_gap);
  }
};

// With several channels, the force of each on side a (N) per interaction, for the stress of each
// channel; stored only while `keep` is set (a lubricated list: 48 B per pair and evaluation in
// double that a step whose forces nobody reads per channel need not write). An evaluation that
// does not keep them empties the arrays (their capacity stays), so they hold values exactly when
// they hold the last evaluation's forces (kept): a checkpoint carries them as they are, and a
// restored engine knows them kept or not by the same test.
template <std::floating_point T, int C>
struct ChannelSplit {
  std::array<std::vector<T>, C> fx, fy, fz;
  bool keep = true;

  bool kept() const { return !fx[0].empty(); }
  // Sizes the arrays for an evaluation of n interactions. Forces not kept at the last evaluation
  // are zeros again first: the pair stage stores nothing for the entries it knows to be zeros
  // (zero_lanes), and their channel forces must then hold zeros too.
  void resize(std::size_t n) {
    const bool were_kept = kept();
    for_each_array([&](std::vector<T>& v) {
      if (!keep) return v.clear();
      resize_for_overwrite(v, n);
      if (!were_kept) std::fill(v.begin(), v.end(), T(0));
    });
  }
  template <class F>
  void for_each_array(F&& f) {
    for (int c = 0; c < C; ++c)
      f(fx[c]), f(fy[c]), f(fz[c]);
  }
  // f(array) for every array an evaluation stores into now.
  template <class F>
  void for_each_stored(F&& f) {
    if (keep) for_each_array(f);
  }
  // Channel c's force f for a batch's interactions (detail::Run or detail::Picked).
  template <class E, class B>
  void store(const E& entries, int c, const Vec3<B>& f) {
    if (keep) entries.store(fx[c], f.x), entries.store(fy[c], f.y), entries.store(fz[c], f.z);
  }
  void add(int c, std::size_t q, const Vec3<T>& f) {
    if (kept()) fx[c][q] += f.x, fy[c][q] += f.y, fz[c][q] += f.z;
  }
  Vec3<T> at(int c, std::size_t q) const { return {fx[c][q], fy[c][q], fz[c][q]}; }
};
// One channel has nothing to split or keep: its force is the record's total, always there.
template <std::floating_point T>
struct ChannelSplit<T, 1> {
  static constexpr bool kept() { return true; }
  void resize(std::size_t) {}
  template <class F>
  void for_each_stored(F&&) {}
  template <class F>
  void for_each_array(F&&) {}
  template <class E, class B>
  void store(const E&, int, const Vec3<B>&) {}
  void add(int, std::size_t, const Vec3<T>&) {}
};

// What the pair stage leaves per interaction for the per-particle sum and the measurements.
// `moments`: the model has tangential forces, so the sum forms torques (Model::needs_rotation).
template <std::floating_point T, int C, bool moments = true>
struct InteractionForces {
  // One record per interaction, read whole by the per-particle sum (one vector load; in double
  // with moments one cache line): the force on side a summed over the channels (N), then with
  // moments the moment n x F_t of the total tangential force on side a (N) and half the gap (m).
  // The tangential force acts at the contact point, the middle of the gap, so the torque on either
  // side k is -(r_k + half_gap) n x F_t (sum_on_particle).
  static constexpr std::size_t record_width = moments ? 8 : 4;
  static constexpr std::size_t moment_slot = 3, half_gap_slot = 6; // force at slots 0-2
  std::vector<T, xsimd::aligned_allocator<T, 64>> record;
  ChannelSplit<T, C> channels; // with several channels, the force of each
  // >= 0: every interaction's force is this channel's alone (the others are zero), so the channel
  // forces are the records' and need no arrays (the far field: NamesChannelBeyondGap).
  int sole_channel = -1;
  bool keep_damping = false; // fill `damping` (models with LinearDamping)
  DampingTerms<T> damping;
  // Per block of zero_width entries, the lanes (bit l: entry zero_width b + l) whose stored
  // force, moment and history are zeros from an earlier evaluation of the list generation
  // zero_generation: while such an entry stays out of the model's range the pair stage stores
  // nothing for it (most of a dry list's entries).
  std::vector<std::uint32_t> zero_lanes;
  std::uint64_t zero_generation = 0;
  std::size_t zero_width = 0;

  // Sphere pairs: the in-range entries of sparse blocks are evaluated in full batches of picked
  // entries (detail::Pending); false: every block with an entry in range is evaluated whole.
  bool pick_sparse = true;

  std::size_t size() const { return record.size() / record_width; }
  // Sizes the arrays for an evaluation of n interactions. A list of another length is a new
  // generation, whose first evaluation writes every record, channel force and damping term (the
  // zero lanes start afresh, track_zeros), so their old contents need not survive.
  void resize(std::size_t n) {
    resize_for_overwrite(record, n * record_width);
    channels.resize(n);
    if (keep_damping) damping.for_each_array([n](auto& v) { resize_for_overwrite(v, n); });
  }
  // The force on side a of interaction q summed over the channels (N).
  Vec3<T> total_force(std::size_t q) const {
    const T* r = record.data() + q * record_width;
    return {r[0], r[1], r[2]};
  }
  // Whether force(c, q) holds each channel's force of the last evaluation.
  bool channels_known() const { return channels.kept() || sole_channel >= 0; }
  // The force of channel c on side a of interaction q (N); with several channels only while
  // they are known (channels_known).
  Vec3<T> force(int c, std::size_t q) const {
    if constexpr (C > 1) {
      if (sole_channel < 0) return channels.at(c, q);
      return c == sole_channel ? total_force(q) : Vec3<T>::zero();
    }
    return total_force(q);
  }
  // The moment n x F_t of interaction q (N), zero without moments.
  Vec3<T> moment(std::size_t q) const {
    if constexpr (!moments) return Vec3<T>::zero();
    const T* r = record.data() + q * record_width + moment_slot;
    return {r[0], r[1], r[2]};
  }
  // Half the gap of interaction q (m), as stored with the moment.
  T half_gap(std::size_t q) const requires moments {
    return record[q * record_width + half_gap_slot];
  }
  // Adds the forces of one channel (`from`: a velocity's damping forces, on the same list and
  // with the same half gaps) to channel c, to the records' total force and to their moments.
  void add(int c, const InteractionForces<T, 1, moments>& from) {
    constexpr std::size_t added = moments ? moment_slot + 3 : 3;
    const std::size_t m = from.size();
    parallel_for(m, [&](std::size_t q) {
      for (std::size_t i = 0; i < added; ++i)
        record[record_width * q + i] += from.record[record_width * q + i];
      channels.add(c, q, from.force(0, q));
    });
  }
  // Keeps the zero lanes if they describe this list (its generation) in blocks of `width`, else
  // starts them afresh; a list without a generation (0) is not tracked.
  void track_zeros(const Interactions<T>& list, std::size_t width) {
    const std::size_t blocks = list.generation ? list.size() / width : 0;
    if (list.generation == zero_generation && width == zero_width && zero_lanes.size() == blocks)
      return;
    zero_lanes.assign(blocks, 0);
    zero_generation = list.generation, zero_width = width;
  }
  // The stored forces no longer hold what the zero lanes say (a checkpoint was restored).
  void forget_zeros() { zero_lanes.clear(), zero_width = 0; }
};

// Plane data as arrays so the SIMD path can gather them by plane index.
template <std::floating_point T>
struct PlaneArrays {
  std::vector<T> px, py, pz, nx, ny, nz;
  explicit PlaneArrays(std::span<const Plane<T>> w = {}) {
    for (const auto& pl : w) {
      px.push_back(pl.point[0]), py.push_back(pl.point[1]), pz.push_back(pl.point[2]);
      nx.push_back(pl.normal[0]), ny.push_back(pl.normal[1]), nz.push_back(pl.normal[2]);
    }
  }
};

namespace detail {

// The particles (or planes) on one side of a block, read from per-particle arrays through the
// lane indices (a gather).
template <class B>
struct Gathered {
  // The lanes' indices, copied from the list (E: detail::Run or detail::Picked) so that each
  // gather reads them from memory (simd::gather_at): pulled out of an index register they cost
  // 119 vmovq in pair_block, 12% of its samples (sheared cell of issue 5: 3528-3563 -> 3567-3607
  // steps/s without them; BENCHMARKS.md session 24).
  simd::list_index at[lanes<B>::width];
  template <class E>
  Gathered(const std::vector<simd::list_index>& side, const E& entries) {
    entries.copy_index(side, at);
  }
  template <class T>
  B operator()(const std::vector<T>& v) const {
    return simd::gather_at<B>(v.data(), +at);
  }
};
// Side a of a batch whose lanes all lie among the W particles from `first` (a list is sorted by
// a, and a dry list holds a few pairs per particle, so a block spans two to four particles; a
// lubricated one, ~18 per particle, one or two): each array is read with one load and each lane
// picks its particle by offset (simd::window) instead of a gather. In the sheared cell of issue
// 5, 91% of the pair stage's blocks (BENCHMARKS.md session 24).
template <class B>
struct Window {
  std::size_t first;
  index_of<B> offset;
  template <class T>
  B operator()(const std::vector<T>& v) const {
    return simd::window<B>(v.data() + first, offset);
  }
};
template <class Side, class T>
inline auto read3(const Side& s, const std::vector<T>& x, const std::vector<T>& y,
                  const std::vector<T>& z) {
  return Vec3<decltype(s(x))>{s(x), s(y), s(z)};
}

// The zero lanes of the block starting at q, if its width is the one tracked (the entries past
// the last full block are not).
template <class B, class T, int C, bool M>
inline std::uint32_t* zero_lanes_of(InteractionForces<T, C, M>& out, std::size_t q) {
  constexpr std::size_t W = lanes<B>::width;
  static_assert(W <= 32, "zero_lanes holds 32 lanes");
  return W == out.zero_width && q / W < out.zero_lanes.size() ? &out.zero_lanes[q / W] : nullptr;
}
template <class B>
constexpr std::uint32_t all_lanes = std::uint32_t((std::uint64_t(1) << lanes<B>::width) - 1);

// The interactions of one batch of the pair stage: the run [q, q + W) of the list, or W entries
// anywhere in it (Picked: the in-range entries of sparse blocks, gathered into a full batch).
// Per-entry arrays are read and written through them, so one kernel serves both.
template <class B>
struct Run {
  using batch = B;
  std::size_t q;
  template <class T>
  B load(const std::vector<T>& v) const {
    return simd::load<B>(v.data() + q);
  }
  index_of<B> load_index(const std::vector<simd::list_index>& v) const {
    return simd::load_index<index_of<B>>(v.data() + q);
  }
  void copy_index(const std::vector<simd::list_index>& v, simd::list_index* out) const {
    std::copy_n(v.data() + q, lanes<B>::width, out);
  }
  template <class T>
  void store(std::vector<T>& v, const B& x) const {
    simd::store(v.data() + q, x);
  }
  std::size_t entry(std::size_t lane) const { return q + lane; }
};
template <class B>
struct Picked {
  using batch = B;
  using I = index_of<B>;
  alignas(64) index_t<scalar_of<B>> q[lanes<B>::width];
  I lanes_q() const { return I::load_aligned(q); }
  template <class T>
  B load(const std::vector<T>& v) const {
    return simd::gather_at<B>(v.data(), +q);
  }
  void copy_index(const std::vector<simd::list_index>& v, simd::list_index* out) const {
    for (std::size_t l = 0; l < lanes<B>::width; ++l)
      out[l] = v[std::size_t(q[l])];
  }
  I load_index(const std::vector<simd::list_index>& v) const {
    simd::list_index at[lanes<B>::width];
    copy_index(v, at);
    return simd::load_index<I>(+at);
  }
  template <class T>
  void store(std::vector<T>& v, const B& x) const {
    simd::scatter(v.data(), lanes_q(), x);
  }
  std::size_t entry(std::size_t lane) const { return std::size_t(q[lane]); }
};

// Calls f with side a of a batch (a run or picked entries) of a list over n particles: a window
// when its lanes lie within W particles of the first lane's and those W are below n, else
// gathered. Every array f reads through the side must hold n values (a window loads W of them).
template <class T, class E, class F>
inline void with_side_a(const Interactions<T>& list, const E& entries, std::size_t n, F&& f) {
  using B = typename E::batch;
  if constexpr (!simd::permutes_in_register<B>) {
    f(Gathered<B>(list.a, entries)); // the scalar path, and batches without a permute
  } else {
    using I = index_of<B>;
    using index = index_t<scalar_of<B>>;
    constexpr std::size_t W = lanes<B>::width;
    const std::size_t first = std::size_t(list.a[entries.entry(0)]);
    const I offset = entries.load_index(list.a) - I(index(first));
    if (first + W <= n && simd::all((offset >= I(0)) & (offset < I(index(W)))))
      f(Window<B>{first, offset});
    else
      f(Gathered<B>(list.a, entries));
  }
}
template <class E>
constexpr bool is_run = false;
template <class B>
constexpr bool is_run<Run<B>> = true;

// The records of a batch's interactions (InteractionForces::record): force on side a, and with
// moments the moment n x F_t and the half gap.
template <class B, class E, class T, int C, bool M>
inline void store_record(InteractionForces<T, C, M>& out, const E& entries, const Vec3<B>& f,
                         const Vec3<B>& m, B half_gap) {
  constexpr std::size_t R = InteractionForces<T, C, M>::record_width;
  T* base = out.record.data();
  const auto at = [&](std::size_t lane) { return base + entries.entry(lane) * R; };
  if constexpr (M)
    simd::store_records<R>(at, std::array<B, R>{f.x, f.y, f.z, m.x, m.y, m.z, half_gap, B(0)});
  else
    simd::store_records<R>(at, std::array<B, R>{f.x, f.y, f.z, B(0)});
}

// Whether the pair stage loads and stores the list's history: a model with history, on a list
// that holds one (the far lists hold none: Interactions).
template <PairModel Model, class T>
inline bool loads_history(const Interactions<T>& list) {
  if constexpr (Model::has_history)
    return !list.hx.empty();
  else
    return false;
}

// Evaluates the model on kinematics `kin` and stores the result for the batch's interactions.
template <class B, PairModel Model, class T, int C, bool M, class E>
inline void evaluate_and_store(const Model& model, PairKinematics<B>& kin, const Vec3<B>& w_a,
                               const Vec3<B>& w_b, B lever_a, B lever_b, B half_gap,
                               Interactions<T>& list, InteractionForces<T, C, M>& out,
                               const E& entries) {
  if constexpr (Model::needs_rotation) kin.v_t -= cross(lever_a * w_a + lever_b * w_b, kin.n);
  Vec3<B> hist = Vec3<B>::zero();
  const bool history = loads_history<Model>(list);
  if (history) hist = {entries.load(list.hx), entries.load(list.hy), entries.load(list.hz)};
  if constexpr (LinearDamping<Model>)
    if (out.keep_damping) {
      auto& d = out.damping;
      const Damping<B> c = model.damping(kin);
      entries.store(d.cn, c.normal), entries.store(d.ct, c.tangential);
      entries.store(d.nx, kin.n.x), entries.store(d.ny, kin.n.y), entries.store(d.nz, kin.n.z);
      entries.store(d.half_gap, half_gap);
    }
  ChannelForce<B> ch[C];
  model.evaluate(kin, hist, ch);
  Vec3<B> f_total = Vec3<B>::zero(), ft_total = Vec3<B>::zero();
  for (int c = 0; c < C; ++c) {
    const Vec3<B> f = ch[c].normal * kin.n + ch[c].tangential;
    out.channels.store(entries, c, f);
    f_total += f, ft_total += ch[c].tangential;
  }
  store_record(out, entries, f_total, cross(kin.n, ft_total), half_gap);
  if (history)
    entries.store(list.hx, hist.x), entries.store(list.hy, hist.y), entries.store(list.hz, hist.z);
}

// Zeros for the lanes `which` of the block [q, q + W): entries out of the model's range
// (core/model.hpp, PairModel: no force, history reset), stored without gathering velocities or
// evaluating the model. Few lanes change at a time: those are stored one by one.
template <class B, PairModel Model, class T, int C, bool M>
inline void store_zeros(Interactions<T>& list, InteractionForces<T, C, M>& out, std::size_t q,
                        std::uint32_t which) {
  if (which == 0) return;
  constexpr std::size_t R = InteractionForces<T, C, M>::record_width;
  const bool whole = which == all_lanes<B>;
  const auto each_entry = [&](auto&& f) {
    for (std::uint32_t l = which; l; l &= l - 1)
      f(q + std::size_t(std::countr_zero(l)));
  };
  const auto put = [&](std::vector<T>& v) {
    if (whole)
      simd::store(v.data() + q, B(0));
    else
      each_entry([&](std::size_t e) { v[e] = 0; });
  };
  out.channels.for_each_stored(put);
  if (whole)
    store_record(out, Run<B>{q}, Vec3<B>::zero(), Vec3<B>::zero(), B(0));
  else
    each_entry([&](std::size_t e) { std::fill_n(out.record.data() + e * R, R, T(0)); });
  if (loads_history<Model>(list)) put(list.hx), put(list.hy), put(list.hz);
  if constexpr (LinearDamping<Model>)
    if (out.keep_damping) out.damping.for_each_array(put);
}

// The lanes of the block [q, q + W) out of range (`in_range`: bits of those in range) get zeros,
// stored where they are not zeros already; returns whether any lane is in range.
template <class B, PairModel Model, class T, int C, bool M>
inline bool settle_out_of_range(Interactions<T>& list, InteractionForces<T, C, M>& out,
                                std::size_t q, std::uint32_t in_range) {
  std::uint32_t* zero = zero_lanes_of<B>(out, q);
  const std::uint32_t out_of_range = ~in_range & all_lanes<B>;
  store_zeros<B, Model>(list, out, q, out_of_range & ~(zero ? *zero : 0u));
  if (zero) *zero = out_of_range;
  return in_range != 0;
}

// The material-pair index of each lane; a one-material model has type 0 throughout and reads
// none (8 bytes per pair less to move).
template <class B, PairModel Model, class T, class E>
inline index_of<B> pair_type(const Model& model, const Interactions<T>& list, const E& entries) {
  return model.material_count() > 1 ? entries.load_index(list.type) : index_of<B>(0);
}

// Separation of side a from side b (nearest periodic image), its square and the radii: enough to
// screen a block (lanes_within) without the square root, which only evaluated batches pay
// (pair_geometry).
template <class B>
struct PairSeparation {
  Vec3<B> r;
  B r2, ra, rb;
};
template <class B, class T, class SideA, class SideB>
inline PairSeparation<B> pair_separation(const Particles<T>& p, const NearestImages<T>& image,
                                         const SideA& a, const SideB& b) {
  PairSeparation<B> s;
  s.r = read3(a, p.x, p.y, p.z) - read3(b, p.x, p.y, p.z);
  s.r = {image(s.r.x, 0), image(s.r.y, 1), image(s.r.z, 2)};
  s.r2 = norm2(s.r);
  s.ra = a(p.radius), s.rb = b(p.radius);
  return s;
}
// The lanes whose gap is below max_gap (>= 0): |r| < ra + rb + max_gap, compared squared. At the
// boundary (within rounding) a lane may be judged either way; the model gives it zero force and
// no history (PairModel) if it is evaluated with gap >= max_gap.
template <class B, class T>
inline std::uint32_t lanes_within(const PairSeparation<B>& s, T max_gap) {
  return simd::lane_bits(within_reach(s.r2, s.ra + s.rb, max_gap));
}

// A separation with its distance and gap.
template <class B>
struct PairGeometry : PairSeparation<B> {
  B dist, gap;
};
template <class B>
inline PairGeometry<B> pair_geometry(const PairSeparation<B>& s) {
  const B dist = simd::sqrt(s.r2);
  return {s, dist, dist - s.ra - s.rb};
}

// Sphere-sphere kinematics of a batch whose geometry is known, then the model and the stores.
template <class B, PairModel Model, class T, int C, bool M, class E, class SideA, class SideB>
inline void pair_evaluate(const Model& model, const Particles<T>& p, Interactions<T>& list,
                          InteractionForces<T, C, M>& out, T dt, const E& entries, const SideA& a,
                          const SideB& b, const PairGeometry<B>& g) {
  PairKinematics<B> kin;
  kin.gap = g.gap;
  const B ma = a(p.mass), mb = b(p.mass);
  kin.n = (B(1) / g.dist) * g.r;
  // R* = ra rb/(ra + rb) and m* = ma mb/(ma + mb) from one division.
  const B r_sum = g.ra + g.rb, m_sum = ma + mb, inv = B(1) / (r_sum * m_sum);
  kin.r_eff = g.ra * g.rb * m_sum * inv;
  kin.m_eff = ma * mb * r_sum * inv;
  const Vec3<B> v = read3(a, p.vx, p.vy, p.vz) - read3(b, p.vx, p.vy, p.vz);
  kin.v_n = dot(v, kin.n);
  kin.v_t = v - kin.v_n * kin.n;
  kin.type = pair_type<B>(model, list, entries);
  kin.dt = B(dt);
  // Lever arms to the contact point, the middle of the gap or overlap (Hertz: R - delta/2).
  // Then lever_a + lever_b = |r_ij|, and every pair conserves angular momentum exactly.
  const B half_gap = kin.gap * B(0.5);
  Vec3<B> wa = Vec3<B>::zero(), wb = Vec3<B>::zero();
  if constexpr (Model::needs_rotation)
    wa = read3(a, p.wx, p.wy, p.wz), wb = read3(b, p.wx, p.wy, p.wz);
  evaluate_and_store(model, kin, wa, wb, g.ra + half_gap, g.rb + half_gap, half_gap, list, out,
                     entries);
}

// The in-range entries of sparse blocks that wait for a full batch, one queue per thread. Most
// blocks of a dry list hold one or two contacts among W entries (contacts form and break between
// rebuilds, so they spread over the list): evaluating the model on full batches of picked entries
// instead of on every lane of those blocks saves most of the model's work. Every lane's arithmetic
// is its own, so an entry's force is the same bits in either batch, for any thread count.
template <class B>
struct Pending {
  static constexpr std::size_t W = lanes<B>::width;
  // A block with fewer entries in range than this queues them (dry pair stage at N = 8000:
  // within 3% for 4, 6 and 8 of 8 lanes, 9% slower for 2; BENCHMARKS.md session 8).
  static constexpr unsigned sparse_below = W / 2;
  index_t<scalar_of<B>> q[2 * W];
  std::size_t n = 0;
};

// The first W of the n entries q[0..n) as a batch, or all of them when fewer, padded with copies
// of the first (a copy computes and stores the same values again).
template <class B, class I>
inline Picked<B> pick(const I* q, std::size_t n) {
  Picked<B> e;
  for (std::size_t l = 0; l < lanes<B>::width; ++l)
    e.q[l] = q[l < n ? l : 0];
  return e;
}

// Sphere-sphere: a batch of picked entries, every lane evaluated (one out of range gets the
// model's zeros, PairModel); both sides gathered (picked from sparse blocks, their side a seldom
// fits a window: tried, no gain, BENCHMARKS.md session 24). Out of line (and the model inlined
// here): pair_block, flattened, would otherwise hold a second copy of the model's code.
template <class B, PairModel Model, class T, int C, bool M>
[[gnu::noinline, gnu::flatten]] void
pair_picked(const Model& model, const Particles<T>& p, const NearestImages<T>& image,
            Interactions<T>& list, InteractionForces<T, C, M>& out, T dt, const Picked<B>& e) {
  const Gathered<B> a(list.a, e), b(list.b, e);
  pair_evaluate(model, p, list, out, dt, e, a, b,
                pair_geometry(pair_separation<B>(p, image, a, b)));
}

// Evaluates the first W queued entries, or all of them when fewer (pick).
template <class B, PairModel Model, class T, int C, bool M>
void evaluate_pending(const Model& model, const Particles<T>& p, const NearestImages<T>& image,
                      Interactions<T>& list, InteractionForces<T, C, M>& out, T dt,
                      Pending<B>& pending) {
  const std::size_t taken = std::min(pending.n, Pending<B>::W);
  const Picked<B> e = pick<B>(pending.q, pending.n);
  std::copy(pending.q + taken, pending.q + pending.n, pending.q);
  pending.n -= taken;
  pair_picked(model, p, image, list, out, dt, e);
}

// How many entries ahead the pair stage prefetches side b's positions and radii, what the screen
// gathers first: once the particles no longer fit the caches, those gathers wait on memory (perf,
// N = 1e6 dry: the first gathers of side b hold ~45% of pair_block's samples), and a gather's
// indices are nothing a hardware prefetcher can follow. 32, 64 and 128 entries ran alike at 1e6
// (BENCHMARKS.md session 22).
inline constexpr std::size_t prefetch_ahead = 64;
template <std::size_t W, class T>
inline void prefetch_side_b(const Particles<T>& p, const Interactions<T>& list, std::size_t q) {
  if (q + prefetch_ahead + W > list.size()) return;
  const auto* ahead = list.b.data() + q + prefetch_ahead;
  for (std::size_t l = 0; l < W; ++l) {
    const auto j = std::size_t(ahead[l]);
    __builtin_prefetch(p.x.data() + j), __builtin_prefetch(p.y.data() + j);
    __builtin_prefetch(p.z.data() + j), __builtin_prefetch(p.radius.data() + j);
  }
}

// The velocities, spins and masses of both sides of the entries `lanes` of the block at q, which
// wait in the queue for a full batch (Pending): at large N they are not in cache when the batch is
// evaluated (N = 1e6 dry: 86-88 -> 83 ms per step; BENCHMARKS.md session 22).
template <class T>
inline void prefetch_kinematics(const Particles<T>& p, const Interactions<T>& list, std::size_t q,
                                std::uint32_t lanes) {
  for (; lanes; lanes &= lanes - 1) {
    const std::size_t e = q + std::size_t(std::countr_zero(lanes));
    for (const std::size_t k : {std::size_t(list.a[e]), std::size_t(list.b[e])})
      for (const auto* v : {&p.vx, &p.vy, &p.vz, &p.wx, &p.wy, &p.wz, &p.mass})
        __builtin_prefetch(v->data() + k);
  }
}

// Sphere-sphere: interactions [q, q + width(B)); `prefetch`: side b's positions prefetch_ahead
// entries on (prefetch_side_b), and the kinematics of the entries queued (prefetch_kinematics).
// `flatten` inlines the model into the block: left to itself GCC calls HertzMindlin::evaluate out
// of line in some translation units (perf: ~15% of the step in bench_step), passing the kinematics
// through memory.
template <class B, PairModel Model, class T, int C, bool M, class P>
[[gnu::flatten]] inline void pair_block(const Model& model, const Particles<T>& p,
                                        const NearestImages<T>& image, Interactions<T>& list,
                                        InteractionForces<T, C, M>& out, T dt, std::size_t q,
                                        Pending<P>& pending, bool prefetch) {
  const Gathered<B> b(list.b, Run<B>{q});
  if (prefetch) prefetch_side_b<lanes<B>::width>(p, list, q);
  with_side_a(list, Run<B>{q}, p.size(), [&](const auto& a) {
    const PairSeparation<B> s = pair_separation<B>(p, image, a, b);
    const std::uint32_t lanes_in_range = lanes_within(s, model.max_gap());
    if (!settle_out_of_range<B, Model>(list, out, q, lanes_in_range)) return;
    if constexpr (std::is_same_v<B, P>)
      if (out.pick_sparse && unsigned(std::popcount(lanes_in_range)) < Pending<P>::sparse_below) {
        for (std::size_t l = 0; l < Pending<P>::W; ++l) // branch-free append of the lanes in range
          pending.q[pending.n] = index_t<T>(q + l), pending.n += (lanes_in_range >> l) & 1u;
        if (prefetch) prefetch_kinematics(p, list, q, lanes_in_range);
        if (pending.n >= Pending<P>::W) evaluate_pending(model, p, image, list, out, dt, pending);
        return;
      }
    pair_evaluate(model, p, list, out, dt, Run<B>{q}, a, b, pair_geometry(s));
  });
}

// Sphere-plane: the plane is fixed, has R* = R and m* = m (PHYSICS.md, sphere-plane). A run of
// the list settles its lanes out of range first (zero lanes); picked entries are all evaluated.
template <class B, PairModel Model, class T, int C, bool M, class E>
[[gnu::flatten]] inline void plane_block(const Model& model, const Particles<T>& p,
                                         const PlaneArrays<T>& w, Interactions<T>& list,
                                         InteractionForces<T, C, M>& out, T dt, const E& entries) {
  const Gathered<B> b(list.b, entries);
  with_side_a(list, entries, p.size(), [&](const auto& a) {
    const Vec3<B> nrm = read3(b, w.nx, w.ny, w.nz);
    const Vec3<B> r = read3(a, p.x, p.y, p.z) - read3(b, w.px, w.py, w.pz);
    const B dist = dot(r, nrm);
    const B ra = a(p.radius);
    PairKinematics<B> kin;
    kin.n = nrm;
    kin.gap = dist - ra;
    if constexpr (is_run<E>)
      if (!settle_out_of_range<B, Model>(list, out, entries.q,
                                         simd::lane_bits(kin.gap < B(model.max_gap()))))
        return;
    kin.r_eff = ra;
    kin.m_eff = a(p.mass);
    const Vec3<B> v = read3(a, p.vx, p.vy, p.vz);
    kin.v_n = dot(v, kin.n);
    kin.v_t = v - kin.v_n * kin.n;
    kin.type = pair_type<B>(model, list, entries);
    kin.dt = B(dt);
    Vec3<B> wa = Vec3<B>::zero();
    if constexpr (Model::needs_rotation) wa = read3(a, p.wx, p.wy, p.wz);
    const B half_gap = kin.gap * B(0.5);
    evaluate_and_store(model, kin, wa, Vec3<B>::zero(), ra + half_gap, B(0), half_gap, list, out,
                       entries);
  });
}

} // namespace detail

// Which arithmetic the pair stage uses: the SIMD path, or the scalar reference alone.
enum class Path { simd, scalar };

// The block width of a path.
template <Path path, class T>
constexpr std::size_t block_width = path == Path::simd ? xsimd::batch<T>::size : 1;

// Evaluates every interaction of `list`: block(entries, pending) for the runs of W entries
// (detail::Run), split among threads in contiguous ranges (`shares`: their widths; equal
// without), then finish(pending) on each thread (the entries it queued); results depend neither
// on the thread count nor on the split. The SIMD path takes the entries past the last full run as
// one padded batch of picked entries (detail::pick): the SIMD arithmetic of every other entry, so
// an entry's result does not depend on where the list ends, which a pruned list moves at every
// prune (the scalar path's multiply-adds contract differently).
template <Path path, class T, int C, bool M, class Block, class Finish>
void evaluate_all(const Interactions<T>& list, InteractionForces<T, C, M>& out, Block&& block,
                  Finish&& finish, ThreadShares* shares = nullptr) {
  using Batch = xsimd::batch<T>;
  using B = std::conditional_t<path == Path::simd, Batch, T>;
  const std::size_t n = list.size();
  out.resize(n);
  constexpr std::size_t W = block_width<path, T>;
  const std::size_t full = n / W;
  ThreadShares equal; // without shares of the caller's: equal ranges
  ThreadShares& split = shares ? *shares : equal;
  // A short list (the plane entries: a few hundred) costs less than waking the other threads.
  constexpr std::size_t min_parallel_blocks = 256;
  on_threads(
      [&] {
        const auto mine = split.mine(full);
        detail::Pending<Batch> pending;
        for (std::size_t blk = mine.first; blk < mine.last; ++blk)
          block(detail::Run<B>{blk * W}, pending);
        finish(pending);
        split.done(mine);
      },
      full >= min_parallel_blocks);
  if constexpr (path == Path::simd)
    if (full * W < n) {
      std::array<index_t<T>, lanes<Batch>::width> q{};
      for (std::size_t e = full * W; e < n; ++e)
        q[e - full * W] = index_t<T>(e);
      detail::Pending<Batch> none; // picked entries are evaluated, never queued
      block(detail::pick<Batch>(q.data(), n - full * W), none);
    }
}
// The same without queued entries.
template <Path path, class T, int C, bool M, class Block>
void evaluate_all(const Interactions<T>& list, InteractionForces<T, C, M>& out, Block&& block) {
  evaluate_all<path>(
      list, out, [&](const auto& entries, auto&) { block(entries); }, [](auto&) {});
}

// `shares`: how the threads divide the list (by default equally); `prefetch`: side b's positions
// ahead of the screen and the queued entries' kinematics (detail::prefetch_side_b,
// prefetch_kinematics; for particles beyond the caches: Engine).
template <Path path = Path::simd, PairModel Model, class T, int C, bool M>
void evaluate_pairs(const Model& model, const Particles<T>& p, const Box<T>& box,
                    Interactions<T>& list, InteractionForces<T, C, M>& out, T dt,
                    ThreadShares* shares = nullptr, bool prefetch = false) {
  out.track_zeros(list, block_width<path, T>);
  const NearestImages<T> image(box);
  evaluate_all<path>(
      list, out,
      [&]<class E>(const E& entries, auto& pending) {
        if constexpr (detail::is_run<E>)
          detail::pair_block<typename E::batch>(model, p, image, list, out, dt, entries.q, pending,
                                                prefetch);
        else
          detail::pair_picked(model, p, image, list, out, dt, entries);
      },
      [&](auto& pending) {
        while (pending.n > 0)
          detail::evaluate_pending(model, p, image, list, out, dt, pending);
      },
      shares);
}

template <Path path = Path::simd, PairModel Model, class T, int C, bool M>
void evaluate_planes(const Model& model, const Particles<T>& p, const PlaneArrays<T>& w,
                     Interactions<T>& list, InteractionForces<T, C, M>& out, T dt) {
  out.track_zeros(list, block_width<path, T>);
  evaluate_all<path>(list, out, [&]<class E>(const E& entries) {
    detail::plane_block<typename E::batch>(model, p, w, list, out, dt, entries);
  });
}

// A list and its records, for the per-particle sums.
template <class T, int C, bool M>
struct Summed {
  const Interactions<T>& list;
  const InteractionForces<T, C, M>& forces;
};

// The force and torque on particle k (radius r_k) from every interaction it is in on the lists
// `from`, list after list, each in list order (a fixed order: the sums are the same for any thread
// count). Always inlined into the per-particle loops: GCC had called it out of line there (perf: a
// call per particle).
template <class T, int C, bool M, class... More>
[[gnu::always_inline]] inline void sum_on_lists(std::size_t k, T r_k, T (&f)[3], T (&t)[3],
                                                const Summed<T, C, M>& from, const More&... more) {
  using Forces = InteractionForces<T, C, M>;
  constexpr std::size_t R = Forces::record_width;
  // One accumulator as wide as a record: acc += coef * record per entry, one vector multiply-add.
  // coef is +-1 on the force (side b takes minus the force on a) and -(r_k + half gap) on the
  // moment (InteractionForces): the same roundings as separate scalar sums (a product with +-1 is
  // exact), with the sign taken without a branch (the sides alternate unpredictably).
  // The accumulator is one register where the target has a vector of R values (V), else an array.
  using V = xsimd::make_sized_batch_t<T, R>;
  using Acc = std::conditional_t<std::is_void_v<V>, std::array<T, R>, V>;
  Acc acc{};
  const auto add = [&](const Forces& forces, std::size_t q, bool on_side_b) {
    const T* rec = std::assume_aligned<R * sizeof(T)>(forces.record.data() + q * R);
    // The sign read from a table: a conditional became a branch (mispredicted half the time).
    static constexpr T signs[2] = {1, -1};
    const T sign = signs[on_side_b], neg_r = -r_k;
    T half_gap = 0;
    if constexpr (M) half_gap = rec[Forces::half_gap_slot];
    if constexpr (std::is_void_v<V>) {
      for (std::size_t i = 0; i < R; ++i)
        acc[i] = std::fma(i < Forces::moment_slot ? sign : neg_r - half_gap, rec[i], acc[i]);
    } else {
      // Slots 6 and 7 accumulate products with the half gap and zero: never read.
      static constexpr T slot[8] = {0, 1, 2, 3, 4, 5, 6, 7};
      const auto is_force = V::load_unaligned(slot) < V(T(Forces::moment_slot));
      const V coef = xsimd::select(is_force, V(sign), V(neg_r) - V(half_gap));
      acc = xsimd::fma(coef, V::load_aligned(rec), acc);
    }
  };
  const auto add_list = [&](const Summed<T, C, M>& s) {
    s.list.for_each_of(k, [&](std::size_t q, bool b) { add(s.forces, q, b); });
  };
  add_list(from);
  (add_list(more), ...);
  alignas(64) T sum[R];
  if constexpr (std::is_void_v<V>)
    std::copy(acc.begin(), acc.end(), sum);
  else
    acc.store_aligned(sum);
  for (int a = 0; a < 3; ++a) {
    f[a] = sum[a], t[a] = 0;
    if constexpr (M) t[a] = sum[3 + a];
  }
}

// The same over a neighbour list's pairs (records F) and planes (records W).
template <class T, int C, bool M>
[[gnu::always_inline]] inline void sum_on_particle(std::size_t k, T r_k, const NeighborList<T>& nl,
                                                   const InteractionForces<T, C, M>& F,
                                                   const InteractionForces<T, C, M>& W, T (&f)[3],
                                                   T (&t)[3]) {
  sum_on_lists(k, r_k, f, t, Summed<T, C, M>{nl.pairs, F}, Summed<T, C, M>{nl.planes, W});
}

} // namespace dem
