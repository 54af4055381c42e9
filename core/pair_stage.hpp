#pragma once
// The pair loop, written once. For a block of W interactions it gathers the state of both sides,
// forms the kinematics, calls the model and stores one record per interaction (force, moment,
// half gap) for the per-particle sum. Instantiated with B = T it is the scalar reference path, with
// B = xsimd::batch<T> the SIMD path; the particle stage then sums per particle in a fixed order.
#include "core/box.hpp"
#include "core/model.hpp"
#include "core/pair_list.hpp"
#include "core/particles.hpp"
#include <algorithm>
#include <cmath>
#include <memory>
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
  // With several channels the force of each on side a (N), for the stress of each channel.
  static constexpr int split_channels = C > 1 ? C : 0;
  std::array<std::vector<T>, split_channels> fx, fy, fz;
  bool keep_damping = false; // fill `damping` (models with LinearDamping)
  DampingTerms<T> damping;
  // Blocks (of idle_width entries) that held no entry in the model's range at the last
  // evaluation of the list generation idle_generation: their zeros are stored, and while they
  // stay out of range the pair stage stores nothing for them (most of a dry list's far part).
  std::vector<std::uint8_t> idle;
  std::uint64_t idle_generation = 0;
  std::size_t idle_width = 0;

  std::size_t size() const { return record.size() / record_width; }
  void resize(std::size_t n) {
    record.resize(n * record_width);
    for (int c = 0; c < split_channels; ++c)
      fx[c].resize(n), fy[c].resize(n), fz[c].resize(n);
    if (keep_damping) damping.for_each_array([n](auto& v) { v.resize(n); });
  }
  // The force on side a of interaction q summed over the channels (N).
  Vec3<T> total_force(std::size_t q) const {
    const T* r = record.data() + q * record_width;
    return {r[0], r[1], r[2]};
  }
  // The force of channel c on side a of interaction q (N).
  Vec3<T> force(int c, std::size_t q) const {
    if constexpr (split_channels > 0) return {fx[c][q], fy[c][q], fz[c][q]};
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
#pragma omp parallel for schedule(static)
    for (std::size_t q = 0; q < m; ++q) {
      for (std::size_t i = 0; i < added; ++i)
        record[record_width * q + i] += from.record[record_width * q + i];
      if constexpr (split_channels > 0) {
        const Vec3<T> f = from.force(0, q);
        fx[c][q] += f.x, fy[c][q] += f.y, fz[c][q] += f.z;
      }
    }
  }
  // Keeps the idle flags if they describe this list (its generation) in blocks of `width`, else
  // starts them afresh; a list without a generation (0) is not tracked.
  void track_idle(const Interactions<T>& list, std::size_t width) {
    const std::size_t blocks = list.generation ? list.size() / width : 0;
    if (list.generation == idle_generation && width == idle_width && idle.size() == blocks) return;
    idle.assign(blocks, 0);
    idle_generation = list.generation, idle_width = width;
  }
  // The stored forces no longer hold what the flags say (a checkpoint was restored).
  void forget_idle() { idle.clear(), idle_width = 0; }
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

// The particles (or planes) on one side of a block, read from per-particle arrays: through the
// lane indices (a gather), or one read broadcast to every lane when all lanes have one particle.
template <class B>
struct Gathered {
  index_of<B> idx;
  template <class T>
  B operator()(const std::vector<T>& v) const {
    return simd::gather<B>(v.data(), idx);
  }
};
template <class B>
struct Broadcast {
  std::size_t k;
  template <class T>
  B operator()(const std::vector<T>& v) const {
    return B(v[k]);
  }
};
template <class Side, class T>
inline auto read3(const Side& s, const std::vector<T>& x, const std::vector<T>& y,
                  const std::vector<T>& z) {
  return Vec3<decltype(s(x))>{s(x), s(y), s(z)};
}

// Calls f with side a of the block [q, q + W). Consecutive entries often share it (a lubricated
// list holds ~22 pairs per particle, so most 8-pair blocks have a single a): then each array is
// read once and broadcast instead of gathered.
template <class B, class T, class F>
inline void with_side_a(const Interactions<T>& list, std::size_t q, F&& f) {
  using I = index_of<B>;
  const I idx = simd::load_index<I>(list.a.data() + q);
  if (simd::all(idx == I(list.a[q])))
    f(Broadcast<B>{std::size_t(list.a[q])});
  else
    f(Gathered<B>{idx});
}

// The idle flag of the block starting at q, if its width is the one tracked (the SIMD path's
// scalar tail is not).
template <class B, class T, int C, bool M>
inline std::uint8_t* idle_flag(InteractionForces<T, C, M>& out, std::size_t q) {
  constexpr std::size_t W = lanes<B>::width;
  return W == out.idle_width && q / W < out.idle.size() ? &out.idle[q / W] : nullptr;
}

// The records of the interactions [q, q + width(B)) (InteractionForces::record): force on side a,
// and with moments the moment n x F_t and the half gap.
template <class B, class T, int C, bool M>
inline void store_record(InteractionForces<T, C, M>& out, std::size_t q, const Vec3<B>& f,
                         const Vec3<B>& m, B half_gap) {
  constexpr std::size_t R = InteractionForces<T, C, M>::record_width;
  T* dst = out.record.data() + q * R;
  if constexpr (M)
    simd::store_transposed<R>(dst, std::array<B, R>{f.x, f.y, f.z, m.x, m.y, m.z, half_gap, B(0)});
  else
    simd::store_transposed<R>(dst, std::array<B, R>{f.x, f.y, f.z, B(0)});
}

// Evaluates the model on kinematics `kin` and stores the result for interaction q.
template <class B, PairModel Model, class T, int C, bool M>
inline void evaluate_and_store(const Model& model, PairKinematics<B>& kin, const Vec3<B>& w_a,
                               const Vec3<B>& w_b, B lever_a, B lever_b, B half_gap,
                               Interactions<T>& list, InteractionForces<T, C, M>& out,
                               std::size_t q) {
  if (std::uint8_t* idle = idle_flag<B>(out, q)) *idle = 0;
  if constexpr (Model::needs_rotation) kin.v_t -= cross(lever_a * w_a + lever_b * w_b, kin.n);
  Vec3<B> hist = Vec3<B>::zero();
  if constexpr (Model::has_history)
    hist = {simd::load<B>(list.hx.data() + q), simd::load<B>(list.hy.data() + q),
            simd::load<B>(list.hz.data() + q)};
  if constexpr (LinearDamping<Model>)
    if (out.keep_damping) {
      auto& d = out.damping;
      const Damping<B> c = model.damping(kin);
      simd::store(d.cn.data() + q, c.normal), simd::store(d.ct.data() + q, c.tangential);
      simd::store(d.nx.data() + q, kin.n.x), simd::store(d.ny.data() + q, kin.n.y),
          simd::store(d.nz.data() + q, kin.n.z);
      simd::store(d.half_gap.data() + q, half_gap);
    }
  ChannelForce<B> ch[C];
  model.evaluate(kin, hist, ch);
  Vec3<B> f_total = Vec3<B>::zero(), ft_total = Vec3<B>::zero();
  for (int c = 0; c < C; ++c) {
    const Vec3<B> f = ch[c].normal * kin.n + ch[c].tangential;
    if constexpr (C > 1)
      simd::store(out.fx[c].data() + q, f.x), simd::store(out.fy[c].data() + q, f.y),
          simd::store(out.fz[c].data() + q, f.z);
    f_total += f, ft_total += ch[c].tangential;
  }
  store_record(out, q, f_total, cross(kin.n, ft_total), half_gap);
  if constexpr (Model::has_history) {
    simd::store(list.hx.data() + q, hist.x), simd::store(list.hy.data() + q, hist.y),
        simd::store(list.hz.data() + q, hist.z);
  }
}

// A block with no entry within the model's range: its forces are zero and its history reset
// (core/model.hpp, PairModel), stored without gathering velocities or evaluating the model; if it
// was idle at the last evaluation too, they are stored already.
template <class B, PairModel Model, class T, int C, bool M>
inline void store_idle(Interactions<T>& list, InteractionForces<T, C, M>& out, std::size_t q) {
  std::uint8_t* idle = idle_flag<B>(out, q);
  if (idle && *idle) return;
  if (idle) *idle = 1;
  const B zero(0);
  const auto put = [&](std::vector<T>& v) { simd::store(v.data() + q, zero); };
  for (int c = 0; c < out.split_channels; ++c)
    put(out.fx[c]), put(out.fy[c]), put(out.fz[c]);
  store_record(out, q, Vec3<B>::zero(), Vec3<B>::zero(), zero);
  if constexpr (Model::has_history) put(list.hx), put(list.hy), put(list.hz);
  if constexpr (LinearDamping<Model>)
    if (out.keep_damping) out.damping.for_each_array(put);
}

// The material-pair index of each lane; a one-material model has type 0 throughout and reads
// none (8 bytes per pair less to move).
template <class B, PairModel Model, class T>
inline index_of<B> pair_type(const Model& model, const Interactions<T>& list, std::size_t q) {
  using I = index_of<B>;
  return model.material_count() > 1 ? simd::load_index<I>(list.type.data() + q) : I(0);
}

// Sphere-sphere: interactions [q, q + width(B)). `flatten` inlines the model into the block: left
// to itself GCC calls HertzMindlin::evaluate out of line in some translation units (perf: ~15% of
// the step in bench_step), passing the kinematics through memory.
template <class B, PairModel Model, class T, int C, bool M>
[[gnu::flatten]] inline void pair_block(const Model& model, const Particles<T>& p,
                                        const Box<T>& box, Interactions<T>& list,
                                        InteractionForces<T, C, M>& out, T dt, std::size_t q) {
  const Gathered<B> b{simd::load_index<index_of<B>>(list.b.data() + q)};
  with_side_a<B>(list, q, [&](const auto& a) {
    Vec3<B> r = read3(a, p.x, p.y, p.z) - read3(b, p.x, p.y, p.z);
    B* comp[3] = {&r.x, &r.y, &r.z};
    for (int ax = 0; ax < 3; ++ax)
      if (box.periodic[ax]) {
        const T L = box.length(ax);
        *comp[ax] = simd::nearest_image(*comp[ax], L, T(1) / L);
      }
    const B dist = simd::sqrt(norm2(r));
    const B ra = a(p.radius), rb = b(p.radius);
    PairKinematics<B> kin;
    kin.gap = dist - ra - rb;
    if (!simd::any(kin.gap < B(model.max_gap()))) return store_idle<B, Model>(list, out, q);
    const B ma = a(p.mass), mb = b(p.mass);
    kin.n = (B(1) / dist) * r;
    // R* = ra rb/(ra + rb) and m* = ma mb/(ma + mb) from one division.
    const B r_sum = ra + rb, m_sum = ma + mb, inv = B(1) / (r_sum * m_sum);
    kin.r_eff = ra * rb * m_sum * inv;
    kin.m_eff = ma * mb * r_sum * inv;
    const Vec3<B> v = read3(a, p.vx, p.vy, p.vz) - read3(b, p.vx, p.vy, p.vz);
    kin.v_n = dot(v, kin.n);
    kin.v_t = v - kin.v_n * kin.n;
    kin.type = pair_type<B>(model, list, q);
    kin.dt = B(dt);
    // Lever arms to the contact point, the middle of the gap or overlap (Hertz: R - delta/2).
    // Then lever_a + lever_b = |r_ij|, and every pair conserves angular momentum exactly.
    const B half_gap = kin.gap * B(0.5);
    Vec3<B> wa = Vec3<B>::zero(), wb = Vec3<B>::zero();
    if constexpr (Model::needs_rotation)
      wa = read3(a, p.wx, p.wy, p.wz), wb = read3(b, p.wx, p.wy, p.wz);
    evaluate_and_store(model, kin, wa, wb, ra + half_gap, rb + half_gap, half_gap, list, out, q);
  });
}

// Sphere-plane: the plane is fixed, has R* = R and m* = m (PHYSICS.md, sphere-plane).
template <class B, PairModel Model, class T, int C, bool M>
[[gnu::flatten]] inline void plane_block(const Model& model, const Particles<T>& p,
                                         const PlaneArrays<T>& w, Interactions<T>& list,
                                         InteractionForces<T, C, M>& out, T dt, std::size_t q) {
  const Gathered<B> b{simd::load_index<index_of<B>>(list.b.data() + q)};
  with_side_a<B>(list, q, [&](const auto& a) {
    const Vec3<B> nrm = read3(b, w.nx, w.ny, w.nz);
    const Vec3<B> r = read3(a, p.x, p.y, p.z) - read3(b, w.px, w.py, w.pz);
    const B dist = dot(r, nrm);
    const B ra = a(p.radius);
    PairKinematics<B> kin;
    kin.n = nrm;
    kin.gap = dist - ra;
    if (!simd::any(kin.gap < B(model.max_gap()))) return store_idle<B, Model>(list, out, q);
    kin.r_eff = ra;
    kin.m_eff = a(p.mass);
    const Vec3<B> v = read3(a, p.vx, p.vy, p.vz);
    kin.v_n = dot(v, kin.n);
    kin.v_t = v - kin.v_n * kin.n;
    kin.type = pair_type<B>(model, list, q);
    kin.dt = B(dt);
    Vec3<B> wa = Vec3<B>::zero();
    if constexpr (Model::needs_rotation) wa = read3(a, p.wx, p.wy, p.wz);
    const B half_gap = kin.gap * B(0.5);
    evaluate_and_store(model, kin, wa, Vec3<B>::zero(), ra + half_gap, B(0), half_gap, list, out,
                       q);
  });
}

} // namespace detail

// Which arithmetic the pair stage uses: the SIMD path, or the scalar reference alone.
enum class Path { simd, scalar };

// The block width of a path.
template <Path path, class T>
constexpr std::size_t block_width = path == Path::simd ? xsimd::batch<T>::size : 1;

// Evaluates every interaction of `list`. Blocks of W are split among threads; the last partial
// block takes the scalar path, so results do not depend on the thread count.
template <Path path, class T, int C, bool M, class Block>
void evaluate_all(const Interactions<T>& list, InteractionForces<T, C, M>& out, Block&& block) {
  using Batch = xsimd::batch<T>;
  const std::size_t n = list.size();
  out.resize(n);
  constexpr std::size_t W = block_width<path, T>;
  const std::size_t full = n / W;
  // A short list (the plane entries: a few hundred) costs less than waking the other threads.
  constexpr std::size_t min_parallel_blocks = 256;
#pragma omp parallel for schedule(static) if (full >= min_parallel_blocks)
  for (std::size_t blk = 0; blk < full; ++blk) {
    if constexpr (path == Path::simd)
      block(Batch{}, blk * W);
    else
      block(T{}, blk * W);
  }
  for (std::size_t q = full * W; q < n; ++q)
    block(T{}, q);
}

template <Path path = Path::simd, PairModel Model, class T, int C, bool M>
void evaluate_pairs(const Model& model, const Particles<T>& p, const Box<T>& box,
                    Interactions<T>& list, InteractionForces<T, C, M>& out, T dt) {
  out.track_idle(list, block_width<path, T>);
  evaluate_all<path>(list, out, [&]<class B>(B, std::size_t q) {
    detail::pair_block<B>(model, p, box, list, out, dt, q);
  });
}

template <Path path = Path::simd, PairModel Model, class T, int C, bool M>
void evaluate_planes(const Model& model, const Particles<T>& p, const PlaneArrays<T>& w,
                     Interactions<T>& list, InteractionForces<T, C, M>& out, T dt) {
  out.track_idle(list, block_width<path, T>);
  evaluate_all<path>(list, out, [&]<class B>(B, std::size_t q) {
    detail::plane_block<B>(model, p, w, list, out, dt, q);
  });
}

// The force and torque on particle k (radius r_k) from every interaction it is in, in list order (a
// fixed order: the sums are the same for any thread count), from the records of the pairs F and
// the planes W. Always inlined into the per-particle loops: GCC had called it out of line there
// (perf: a call per particle).
template <class T, int C, bool M>
[[gnu::always_inline]] inline void sum_on_particle(std::size_t k, T r_k, const NeighborList<T>& nl,
                                                   const InteractionForces<T, C, M>& F,
                                                   const InteractionForces<T, C, M>& W, T (&f)[3],
                                                   T (&t)[3]) {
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
  const auto add = [&](const InteractionForces<T, C, M>& from, std::size_t q, bool on_side_b) {
    const T* rec = std::assume_aligned<R * sizeof(T)>(from.record.data() + q * R);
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
  nl.pairs.for_each_of(k, [&](std::size_t q, bool b) { add(F, q, b); });
  nl.planes.for_each_of(k, [&](std::size_t q, bool b) { add(W, q, b); });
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

} // namespace dem
