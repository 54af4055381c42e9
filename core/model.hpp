#pragma once
// What a force model sees and what it returns. The pair stage computes the kinematics of a pair
// (or of a particle and a plane) once; a model turns them into a normal force and a tangential
// force for its own output channel. Models are policies checked by the PairModel concept.
#include "core/vec3.hpp"
#include <array>
#include <concepts>
#include <string_view>

namespace dem {

template <class B>
struct PairKinematics {
  Vec3<B> n;        // unit normal from j to i (from the plane into the particle)
  B gap;            // surface gap |r_ij| - R_i - R_j (m); negative = overlap
  B r_eff, m_eff;   // R* = R_i R_j/(R_i+R_j), m* = m_i m_j/(m_i+m_j); sphere-plane: R, m
  B v_n;            // (v_i - v_j) . n (m/s); negative while approaching
  Vec3<B> v_t;      // tangential velocity of i's surface relative to j's at the contact point
  index_of<B> type; // material-pair index
  B dt;             // time step (s), for models that integrate a history
};

template <class B>
struct ChannelForce {
  B normal = B(0);                      // along n, on i (positive = repulsive)
  Vec3<B> tangential = Vec3<B>::zero(); // on i; the torque follows from the contact lever arms
};

// The part of a model's force that is linear in the relative velocity u of the contact point:
// F_a = -normal u_n n - tangential u_t, coefficients in N s/m (lubrication, paper Eq. 4). A model
// that declares it can have that part integrated implicitly (core/implicit_damping.hpp).
template <class B>
struct Damping {
  B normal = B(0), tangential = B(0);
};

template <class M>
concept PairModel = requires(const M& m, const PairKinematics<typename M::real>& k,
                             Vec3<typename M::real>& history, ChannelForce<typename M::real>* out) {
  typename M::real;
  { M::channels } -> std::convertible_to<int>; // output channels it writes
  { M::channel_names } -> std::convertible_to<std::array<std::string_view, M::channels>>;
  { M::has_history } -> std::convertible_to<bool>;    // keeps a per-pair 3-vector
  { M::needs_rotation } -> std::convertible_to<bool>; // produces tangential forces
  // Largest gap at which it acts (m): at gap >= max_gap its force is zero and its history reset.
  { m.max_gap() } -> std::convertible_to<typename M::real>;
  { m.material_count() } -> std::convertible_to<int>;
  m.evaluate(k, history, out);
};

// A model with a linear damping part: which output channel carries it, and its coefficients.
template <class M>
concept LinearDamping = PairModel<M> &&
    requires(const M& m, const PairKinematics<typename M::real>& k) {
  { M::damping_channel } -> std::convertible_to<int>;
  { m.damping(k) } -> std::same_as<Damping<typename M::real>>;
};

// A model that can say which one of its output channels carries all of its force on a pair at
// any gap above `gap` (m), no part with history acting there: that channel, or -1 where no single
// one does (parts of several channels act there, or none, or one with history). The far field
// holds such pairs' forces in one array (Engine::far_field).
template <class M>
concept NamesChannelBeyondGap = PairModel<M> && requires(const M& m, typename M::real gap) {
  { m.channel_beyond(gap) } -> std::convertible_to<int>;
};

} // namespace dem
