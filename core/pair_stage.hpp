#pragma once
// The pair loop, written once. For a block of W interactions it gathers the state of both sides,
// forms the kinematics, calls the model and stores the force of each channel and the torques
// contiguously per interaction. Instantiated with B = T it is the scalar reference path, with
// B = xsimd::batch<T> the SIMD path; the particle stage then sums per particle in a fixed order.
#include "core/box.hpp"
#include "core/model.hpp"
#include "core/pair_list.hpp"
#include "core/particles.hpp"
#include <vector>

namespace dem {

// Per interaction, what an implicit solve of the linear damping part needs (core/model.hpp,
// Damping): its coefficients, the unit normal and the lever arms to the contact point.
template <std::floating_point T>
struct DampingTerms {
  std::vector<T> cn, ct;     // N s/m
  std::vector<T> nx, ny, nz; // unit normal from b to a
  std::vector<T> la, lb;     // lever arms of side a and side b (m)
  template <class F>
  void for_each_array(F&& f) {
    f(cn), f(ct), f(nx), f(ny), f(nz), f(la), f(lb);
  }
};

template <std::floating_point T, int C>
struct InteractionForces {
  std::array<std::vector<T>, C> fx, fy, fz; // force on side a, per channel (N)
  std::vector<T> tax, tay, taz;             // torque on side a (N m)
  std::vector<T> tbx, tby, tbz;             // torque on side b
  bool keep_damping = false;                // fill `damping` (models with LinearDamping)
  DampingTerms<T> damping;
  void resize(std::size_t n) {
    for (int c = 0; c < C; ++c)
      fx[c].resize(n), fy[c].resize(n), fz[c].resize(n);
    for (auto* v : {&tax, &tay, &taz, &tbx, &tby, &tbz})
      v->resize(n);
    if (keep_damping) damping.for_each_array([n](auto& v) { v.resize(n); });
  }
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
  const I idx = simd::load<I>(list.a.data() + q);
  if (simd::all(idx == I(list.a[q])))
    f(Broadcast<B>{std::size_t(list.a[q])});
  else
    f(Gathered<B>{idx});
}

// Evaluates the model on kinematics `kin` and stores the result for interaction q.
template <class B, PairModel Model, class T, int C>
inline void evaluate_and_store(const Model& model, PairKinematics<B>& kin, const Vec3<B>& w_a,
                               const Vec3<B>& w_b, B lever_a, B lever_b, Interactions<T>& list,
                               InteractionForces<T, C>& out, std::size_t q) {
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
      simd::store(d.la.data() + q, lever_a), simd::store(d.lb.data() + q, lever_b);
    }
  ChannelForce<B> ch[C];
  model.evaluate(kin, hist, ch);
  Vec3<B> ft_total = Vec3<B>::zero();
  for (int c = 0; c < C; ++c) {
    const Vec3<B> f = ch[c].normal * kin.n + ch[c].tangential;
    simd::store(out.fx[c].data() + q, f.x), simd::store(out.fy[c].data() + q, f.y),
        simd::store(out.fz[c].data() + q, f.z);
    ft_total += ch[c].tangential;
  }
  if constexpr (Model::needs_rotation) {
    // The tangential force acts at the contact point: -lever_a n on side a, +lever_b n on side b.
    const Vec3<B> m = cross(kin.n, ft_total);
    const Vec3<B> ta = -lever_a * m, tb = -lever_b * m;
    simd::store(out.tax.data() + q, ta.x), simd::store(out.tay.data() + q, ta.y),
        simd::store(out.taz.data() + q, ta.z);
    simd::store(out.tbx.data() + q, tb.x), simd::store(out.tby.data() + q, tb.y),
        simd::store(out.tbz.data() + q, tb.z);
  }
  if constexpr (Model::has_history) {
    simd::store(list.hx.data() + q, hist.x), simd::store(list.hy.data() + q, hist.y),
        simd::store(list.hz.data() + q, hist.z);
  }
}

// A block with no entry within the model's range: its forces are zero and its history reset
// (core/model.hpp, PairModel), stored without gathering velocities or evaluating the model.
template <class B, PairModel Model, class T, int C>
inline void store_idle(Interactions<T>& list, InteractionForces<T, C>& out, std::size_t q) {
  const B zero(0);
  const auto put = [&](std::vector<T>& v) { simd::store(v.data() + q, zero); };
  for (int c = 0; c < C; ++c)
    put(out.fx[c]), put(out.fy[c]), put(out.fz[c]);
  if constexpr (Model::needs_rotation)
    for (auto* v : {&out.tax, &out.tay, &out.taz, &out.tbx, &out.tby, &out.tbz})
      put(*v);
  if constexpr (Model::has_history) put(list.hx), put(list.hy), put(list.hz);
  if constexpr (LinearDamping<Model>)
    if (out.keep_damping) out.damping.for_each_array(put);
}

// The material-pair index of each lane; a one-material model has type 0 throughout and reads
// none (8 bytes per pair less to move).
template <class B, PairModel Model, class T>
inline index_of<B> pair_type(const Model& model, const Interactions<T>& list, std::size_t q) {
  using I = index_of<B>;
  return model.material_count() > 1 ? simd::load<I>(list.type.data() + q) : I(0);
}

// Sphere-sphere: interactions [q, q + width(B)). `flatten` inlines the model into the block: left
// to itself GCC calls HertzMindlin::evaluate out of line in some translation units (perf: ~15% of
// the step in bench_step), passing the kinematics through memory.
template <class B, PairModel Model, class T, int C>
[[gnu::flatten]] inline void pair_block(const Model& model, const Particles<T>& p,
                                        const Box<T>& box, Interactions<T>& list,
                                        InteractionForces<T, C>& out, T dt, std::size_t q) {
  const Gathered<B> b{simd::load<index_of<B>>(list.b.data() + q)};
  with_side_a<B>(list, q, [&](const auto& a) {
    Vec3<B> r = read3(a, p.x, p.y, p.z) - read3(b, p.x, p.y, p.z);
    B* comp[3] = {&r.x, &r.y, &r.z};
    for (int ax = 0; ax < 3; ++ax)
      if (box.periodic[ax]) {
        const T L = box.length(ax);
        *comp[ax] -= B(L) * simd::round_nearest(*comp[ax] * B(T(1) / L));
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
    evaluate_and_store(model, kin, wa, wb, ra + half_gap, rb + half_gap, list, out, q);
  });
}

// Sphere-plane: the plane is fixed, has R* = R and m* = m (PHYSICS.md, sphere-plane).
template <class B, PairModel Model, class T, int C>
[[gnu::flatten]] inline void plane_block(const Model& model, const Particles<T>& p,
                                         const PlaneArrays<T>& w, Interactions<T>& list,
                                         InteractionForces<T, C>& out, T dt, std::size_t q) {
  const Gathered<B> b{simd::load<index_of<B>>(list.b.data() + q)};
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
    evaluate_and_store(model, kin, wa, Vec3<B>::zero(), ra + kin.gap * B(0.5), B(0), list, out, q);
  });
}

} // namespace detail

// Which arithmetic the pair stage uses: the SIMD path, or the scalar reference alone.
enum class Path { simd, scalar };

// Evaluates every interaction of `list`. Blocks of W are split among threads; the last partial
// block takes the scalar path, so results do not depend on the thread count.
template <Path path, class T, int C, class Block>
void evaluate_all(const Interactions<T>& list, InteractionForces<T, C>& out, Block&& block) {
  using Batch = xsimd::batch<T>;
  const std::size_t n = list.size();
  out.resize(n);
  constexpr std::size_t W = path == Path::simd ? Batch::size : 1;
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

template <Path path = Path::simd, PairModel Model, class T, int C>
void evaluate_pairs(const Model& model, const Particles<T>& p, const Box<T>& box,
                    Interactions<T>& list, InteractionForces<T, C>& out, T dt) {
  evaluate_all<path>(list, out, [&]<class B>(B, std::size_t q) {
    detail::pair_block<B>(model, p, box, list, out, dt, q);
  });
}

template <Path path = Path::simd, PairModel Model, class T, int C>
void evaluate_planes(const Model& model, const Particles<T>& p, const PlaneArrays<T>& w,
                     Interactions<T>& list, InteractionForces<T, C>& out, T dt) {
  evaluate_all<path>(list, out, [&]<class B>(B, std::size_t q) {
    detail::plane_block<B>(model, p, w, list, out, dt, q);
  });
}

// The force and torque on particle k from every interaction it is in, in list order (a fixed order:
// the sums are the same for any thread count). `rotation`: sum the torques too.
template <bool rotation, class T, int C>
inline void sum_on_particle(std::size_t k, const NeighborList<T>& nl,
                            const InteractionForces<T, C>& F, const InteractionForces<T, C>& W,
                            T (&f)[3], T (&t)[3]) {
  // Accumulated in locals (registers): sums written through f and t inside the loops could alias
  // the force arrays, and the compiler would reload every array's address per entry.
  T fx = 0, fy = 0, fz = 0, tx = 0, ty = 0, tz = 0;
  const auto side_a = [&](const InteractionForces<T, C>& from, std::size_t q) {
    for (int c = 0; c < C; ++c)
      fx += from.fx[c][q], fy += from.fy[c][q], fz += from.fz[c][q];
    if constexpr (rotation) tx += from.tax[q], ty += from.tay[q], tz += from.taz[q];
  };
  nl.pairs.for_each_of(k, [&](std::size_t q) { side_a(F, q); });
  for (auto m = std::size_t(nl.b_begin[k]); m < std::size_t(nl.b_begin[k + 1]); ++m) {
    const auto q = std::size_t(nl.b_pairs[m]);
    for (int c = 0; c < C; ++c)
      fx -= F.fx[c][q], fy -= F.fy[c][q], fz -= F.fz[c][q];
    if constexpr (rotation) tx += F.tbx[q], ty += F.tby[q], tz += F.tbz[q];
  }
  nl.planes.for_each_of(k, [&](std::size_t q) { side_a(W, q); });
  f[0] = fx, f[1] = fy, f[2] = fz, t[0] = tx, t[1] = ty, t[2] = tz;
}

} // namespace dem
