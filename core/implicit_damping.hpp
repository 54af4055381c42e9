#pragma once
// Backward-Euler half-kicks for the part of the pair forces that is linear in the velocities
// (lubrication, paper Eq. 4). Explicitly, that part is stable only for dt < 2 m*/sum(c)
// (PHYSICS.md, time-step limits), which at eta ~ 10 Pa s binds an order of magnitude below the
// contact time. Here a half-kick of length h solves
//     (M + h C) dv = h F
// for the free particles, where F is the force last stored and C = sum over pairs of
// J^T diag(c_n, c_t) J, J mapping the particles' velocities and spins to the relative velocity of
// the contact point (the same map the pair stage uses, so C is symmetric positive semi-definite).
// If F holds the damping force at the velocity v the kick starts from, v + dv is the backward-Euler
// velocity: M (v + dv - v) = h (F_other - C (v + dv)). The engine keeps that so: after the second
// half-kick it adds -C dv to the stored forces (particles and the damping channel of each pair),
// which then hold the damping force of the new velocity, as the stress measurement wants. Wall
// (body) particles are not unknowns: their velocities are imposed (top wall) or follow the loaded
// wall's own explicit kick, so the terms of free-wall pairs are implicit in the free side only
// (stable: the wall body's mass is that of all its particles).
// For C = c (scalar) each half-kick multiplies v by 1/(1 + h c/m): monotone and unconditionally
// stable, first order in h c/m. The solve is Jacobi-preconditioned conjugate gradients; its dot
// products are blocked sums, so the result is the same for any thread count.
#include "core/error.hpp"
#include "core/pair_stage.hpp"
#include "core/parallel.hpp"
#include "core/reduce.hpp"
#include <array>
#include <cmath>
#include <fmt/format.h>
#include <stdexcept>

namespace dem {

// The scheme for a model's linear damping part: explicit within velocity Verlet, or implicit.
enum class DampingScheme { explicit_verlet, backward_euler };

// Velocities and spins of every particle (translation 0..2, rotation 3..5).
template <std::floating_point T>
struct Twist {
  std::array<std::vector<T>, 6> c;
  void reset(std::size_t n) {
    for (auto& v : c)
      v.assign(n, T(0));
  }
};

template <std::floating_point T, bool rotation>
class ImplicitDamping {
public:
  using Forces = InteractionForces<T, 1, rotation>; // the damping forces of a velocity
  // Relative tolerance on the preconditioned residual, sqrt(r.P^-1 r / b.P^-1 b), and the
  // iteration cap beyond which the solve is declared failed (the run stops: reduce dt).
  T tolerance = std::is_same_v<T, float> ? T(1e-4) : T(1e-6);
  int max_iterations = 500;
  Path path = Path::simd; // the engine's: scalar is the reference path

  Twist<T> dv;         // the last solution
  int iterations = 0;  // of the last solve
  double residual = 0; // relative, of the last solve

  // Solves (M + h C) dv = h F for the free particles (body particles keep dv = 0).
  template <int C>
  void solve(const Particles<T>& p, const NeighborList<T>& nl,
             const InteractionForces<T, C, rotation>& pairs,
             const InteractionForces<T, C, rotation>& planes, T h) {
    const std::size_t n = p.size();
    // Zeros everywhere first: body particles (whose storage slots move at every re-sort) keep them.
    for (auto* v : {&dv, &r_, &z_, &s_, &as_})
      v->reset(n);
    if (h != preconditioned_for_) precondition(p, nl, pairs.damping, planes.damping, h);
    // b = h (F, tau) on free particles.
    for_free(p, [&](std::size_t k) {
      const T f[6] = {p.fx[k], p.fy[k], p.fz[k], p.tx[k], p.ty[k], p.tz[k]};
      for (int a = 0; a < dofs; ++a)
        r_.c[a][k] = h * f[a];
    });
    const double bb = inner(r_, r_, true);
    iterations = 0, residual = 0;
    if (!(bb > 0)) return; // no force: dv = 0
    // x0 = 0, so r = b (no mat-vec): the first step then moves along P^-1 b by the optimal
    // length, at least as good as starting from the Jacobi guess P^-1 b. z = s = P^-1 r.
    for_free(p, [&](std::size_t k) {
      for (int a = 0; a < dofs; ++a)
        z_.c[a][k] = s_.c[a][k] = inv_diag_[a / 3][k] * r_.c[a][k];
    });
    double rz = inner(r_, z_);
    const double goal = double(tolerance) * double(tolerance) * bb;
    while (rz > goal) {
      if (++iterations > max_iterations)
        throw std::runtime_error(fmt::format(
            "implicit damping: the solve did not converge in {} iterations (relative residual "
            "{:.3g}, tolerance {:.3g}); reduce dt",
            max_iterations, std::sqrt(rz / bb), double(tolerance)));
      apply(p, nl, pairs.damping, planes.damping, h, s_, as_);
      const T alpha = T(rz / inner(s_, as_));
      for_free(p, [&](std::size_t k) {
        for (int a = 0; a < dofs; ++a) {
          dv.c[a][k] += alpha * s_.c[a][k];
          r_.c[a][k] -= alpha * as_.c[a][k];
          z_.c[a][k] = inv_diag_[a / 3][k] * r_.c[a][k];
        }
      });
      const double rz_next = inner(r_, z_);
      const T beta = T(rz_next / rz);
      rz = rz_next;
      for_free(p, [&](std::size_t k) {
        for (int a = 0; a < dofs; ++a)
          s_.c[a][k] = z_.c[a][k] + beta * s_.c[a][k];
      });
    }
    residual = std::sqrt(rz / bb);
  }

  // New damping terms (a force evaluation): the preconditioner is computed again at the next solve.
  void terms_changed() { preconditioned_for_ = T(-1); }

  // The damping forces of the velocities `x`: per interaction into `pf` and `wf` (records, as the
  // pair stage stores them), and their sum per particle into `sum`.
  void forces_of(const Particles<T>& p, const NeighborList<T>& nl, const DampingTerms<T>& dp,
                 const DampingTerms<T>& dw, const Twist<T>& x, Twist<T>& sum) {
    if (sum.c[0].size() != p.size()) sum.reset(p.size()); // every entry is written below
    interaction_forces(p, nl.pairs, dp, x, pf_, false);
    interaction_forces(p, nl.planes, dw, x, wf_, true);
    parallel_for(p.size(), [&](std::size_t k) {
      T f[3], t[3];
      sum_on_particle(k, p.radius[k], nl, pf_, wf_, f, t);
      for (int a = 0; a < 3; ++a)
        sum.c[a][k] = f[a], sum.c[3 + a][k] = t[a];
    });
  }
  const Forces& pair_forces() const { return pf_; }
  const Forces& plane_forces() const { return wf_; }

private:
  static constexpr int dofs = rotation ? 6 : 3;

  template <class F>
  static void for_free(const Particles<T>& p, F&& f) {
    parallel_for(p.size(), [&](std::size_t k) {
      if (p.body[k] == free_body) f(k);
    });
  }

  // u . v, or u . P^-1 v: fixed-order sums (thread-count independent); body particles hold zeros.
  double inner(const Twist<T>& u, const Twist<T>& v, bool preconditioned = false) const {
    return blocked_sum(u.c[0].size(), 1, [&](std::size_t k, double* acc) {
      for (int a = 0; a < dofs; ++a)
        acc[0] += double(u.c[a][k]) * double(v.c[a][k]) *
                  (preconditioned ? double(inv_diag_[a / 3][k]) : 1.0);
    })[0];
  }

  // Jacobi: per particle the mass (inertia) plus h times the mean diagonal of C's block: a pair
  // adds (c_n + 2 c_t)/3 to translation and (2/3) lever^2 c_t to rotation (the trace over 3).
  void precondition(const Particles<T>& p, const NeighborList<T>& nl, const DampingTerms<T>& dp,
                    const DampingTerms<T>& dw, T h) {
    const std::size_t n = p.size();
    preconditioned_for_ = h;
    inv_diag_[0].assign(n, T(0)), inv_diag_[1].assign(n, T(0));
    const auto& pl = nl.pairs;
    const auto& pw = nl.planes;
    const T third = T(1) / T(3);
    for_free(p, [&](std::size_t k) {
      T tr = 0, rot = 0;
      // A pair adds to both sides alike (the same lever formula, r_k + half gap).
      const auto add = [&](const DampingTerms<T>& d, std::size_t q) {
        const T lever = p.radius[k] + d.half_gap[q];
        tr += d.cn[q] + 2 * d.ct[q], rot += lever * lever * d.ct[q];
      };
      pl.for_each_of(k, [&](std::size_t q, bool) { add(dp, q); });
      pw.for_each_of(k, [&](std::size_t q, bool) { add(dw, q); });
      inv_diag_[0][k] = T(1) / (p.mass[k] + h * third * tr);
      inv_diag_[1][k] = T(1) / (T(1) / p.inv_inertia[k] + h * 2 * third * rot);
    });
  }

  // out = A x = M x + h C x on free particles (C x = minus the damping forces of x).
  void apply(const Particles<T>& p, const NeighborList<T>& nl, const DampingTerms<T>& dp,
             const DampingTerms<T>& dw, T h, const Twist<T>& x, Twist<T>& out) {
    forces_of(p, nl, dp, dw, x, out);
    for_free(p, [&](std::size_t k) {
      for (int a = 0; a < dofs; ++a) {
        const T m = a < 3 ? p.mass[k] : T(1) / p.inv_inertia[k];
        out.c[a][k] = m * x.c[a][k] - h * out.c[a][k];
      }
    });
  }

  // Force on side a (and torques) of every interaction at velocities x: the relative velocity of
  // the contact point u = x_a - x_b - (l_a w_a + l_b w_b) x n, F_a = -c_n u_n n - c_t u_t,
  // moment n x F_t (core/pair_stage.hpp, InteractionForces). Planes are fixed: x_b = 0.
  // Written once for B = T (the scalar reference) and B = xsimd::batch<T>, like the pair stage.
  // `entries`: a run of the list or picked entries (evaluate_all).
  template <class E>
  static void damping_block(const Particles<T>& p, const Interactions<T>& list,
                            const DampingTerms<T>& d, const Twist<T>& x, Forces& out, bool plane,
                            const E& entries) {
    using B = typename E::batch;
    const auto& X = x.c;
    auto at = [&](const std::vector<T>& v) { return entries.load(v); };
    const Vec3<B> n{at(d.nx), at(d.ny), at(d.nz)};
    const B half_gap = at(d.half_gap), ct = at(d.ct);
    Vec3<B> u, spin = Vec3<B>::zero();
    detail::with_side_a(list, entries, p.size(), [&](const auto& a) {
      u = detail::read3(a, X[0], X[1], X[2]);
      if constexpr (rotation) spin = (a(p.radius) + half_gap) * detail::read3(a, X[3], X[4], X[5]);
    });
    if (!plane) {
      const detail::Gathered<B> b(list.b, entries);
      u -= detail::read3(b, X[0], X[1], X[2]);
      if constexpr (rotation) spin += (b(p.radius) + half_gap) * detail::read3(b, X[3], X[4], X[5]);
    }
    if constexpr (rotation) u -= cross(spin, n);
    const B un = dot(u, n);
    const Vec3<B> ft = -ct * (u - un * n);
    const Vec3<B> f = (-at(d.cn) * un) * n + ft;
    detail::store_record(out, entries, f, cross(n, ft), half_gap);
  }

  void interaction_forces(const Particles<T>& p, const Interactions<T>& list,
                          const DampingTerms<T>& d, const Twist<T>& x, Forces& out,
                          bool plane) const {
    auto block = [&](const auto& entries) { damping_block(p, list, d, x, out, plane, entries); };
    if (path == Path::simd)
      evaluate_all<Path::simd>(list, out, block);
    else
      evaluate_all<Path::scalar>(list, out, block);
  }

  std::array<std::vector<T>, 2> inv_diag_; // translation, rotation
  T preconditioned_for_ = T(-1);           // the h of inv_diag_; -1: terms changed since
  Twist<T> r_, z_, s_, as_;
  Forces pf_, wf_;
};

} // namespace dem
