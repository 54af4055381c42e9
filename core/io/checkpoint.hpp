#pragma once
// Checkpoints: a binary file with a magic, a format version, a JSON header (the case's own state)
// and the engine's arrays, closed by an FNV-1a checksum of everything before it. Written to a
// temporary file and renamed, so a crash mid-write leaves the previous checkpoint intact. A
// truncated or altered file is refused. The engine's arrays follow from Particles::for_each_field.
#include "core/error.hpp"
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace dem::io {

inline constexpr char checkpoint_magic[8] = {'D', 'E', 'M', 'C', 'K', 'P', 'T', '\n'};
inline constexpr std::uint32_t checkpoint_version = 17;

inline std::uint64_t fnv1a(const std::string& bytes) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : bytes)
    h = (h ^ c) * 1099511628211ull;
  return h;
}

class CheckpointWriter {
public:
  template <class V>
  void scalar(const V& v) {
    buf_.append(reinterpret_cast<const char*>(&v), sizeof(V));
  }
  template <class V, class A>
  void array(const std::vector<V, A>& v) {
    scalar<std::uint64_t>(v.size());
    if (!v.empty()) buf_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(V));
  }
  void text(const std::string& s) {
    scalar<std::uint64_t>(s.size());
    buf_.append(s);
  }
  void save(const std::filesystem::path& file, const nlohmann::json& header) const {
    std::string out(checkpoint_magic, 8);
    out.append(reinterpret_cast<const char*>(&checkpoint_version), 4);
    const std::string h = header.dump();
    const std::uint64_t hn = h.size();
    out.append(reinterpret_cast<const char*>(&hn), 8);
    out += h;
    out += buf_;
    const std::uint64_t sum = fnv1a(out);
    out.append(reinterpret_cast<const char*>(&sum), 8);
    const auto tmp = file.string() + ".tmp";
    {
      std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
      f.write(out.data(), std::streamsize(out.size()));
      if (!f) throw std::runtime_error("cannot write checkpoint " + tmp);
    }
    std::filesystem::rename(tmp, file);
  }

private:
  std::string buf_;
};

class CheckpointReader {
public:
  explicit CheckpointReader(const std::filesystem::path& file) : name_(file.string()) {
    std::ifstream f(file, std::ios::binary);
    if (!f) throw InputError("cannot read checkpoint " + name_);
    data_.assign(std::istreambuf_iterator<char>(f), {});
    if (data_.size() < 28 || std::memcmp(data_.data(), checkpoint_magic, 8) != 0)
      throw InputError(name_ + " is not a checkpoint of this engine (bad magic or too short)");
    std::uint32_t version;
    std::memcpy(&version, data_.data() + 8, 4);
    if (version != checkpoint_version)
      throw InputError(fmt::format("{}: checkpoint version {}; this build reads version {}", name_,
                                   version, checkpoint_version));
    std::uint64_t sum;
    std::memcpy(&sum, data_.data() + data_.size() - 8, 8);
    if (fnv1a(data_.substr(0, data_.size() - 8)) != sum)
      throw InputError(name_ +
                       " is truncated or corrupt (checksum mismatch); refusing to restart from it");
    pos_ = 12;
    const auto hn = scalar<std::uint64_t>();
    need(hn);
    header_ = nlohmann::json::parse(data_.substr(pos_, hn));
    pos_ += hn;
  }
  const nlohmann::json& header() const { return header_; }
  template <class V>
  V scalar() {
    need(sizeof(V));
    V v;
    std::memcpy(&v, data_.data() + pos_, sizeof(V));
    pos_ += sizeof(V);
    return v;
  }
  template <class V, class A>
  void array(std::vector<V, A>& v) {
    const auto n = scalar<std::uint64_t>();
    need(n * sizeof(V));
    v.resize(n);
    if (n > 0) std::memcpy(v.data(), data_.data() + pos_, n * sizeof(V)); // an empty one: no data()
    pos_ += n * sizeof(V);
  }
  std::string text() {
    const auto n = scalar<std::uint64_t>();
    need(n);
    std::string s = data_.substr(pos_, n);
    pos_ += n;
    return s;
  }

private:
  void need(std::uint64_t n) const {
    if (pos_ + n + 8 > data_.size())
      throw InputError(name_ + " is truncated (record past the end)");
  }
  std::string name_, data_;
  std::size_t pos_ = 0;
  nlohmann::json header_;
};

// The engine's state: particles (every field, forces included), bodies, clock, the pair and
// plane lists with their history (and the damping terms of an implicit scheme), and the far field
// (its split, its held forces and their age), exactly as they are (no rebuild on restart:
// bit-identical).
template <class E>
void save_engine(CheckpointWriter& w, E& e) {
  e.particles.for_each_field([&](auto& v) { w.array(v); });
  w.scalar<std::uint64_t>(e.bodies.size());
  for (const auto& b : e.bodies)
    w.scalar(b);
  w.scalar(e.time), w.scalar(e.step_count), w.scalar(e.dt), w.scalar(e.skin);
  w.scalar(e.prune_margin_of_skin);
  // One held state per shell (Engine::setup sizes them): the reader sizes them by the shells.
  if (e.far_age.size() != e.far_field.size() || e.far_forces.size() != e.far_field.size() ||
      e.neighbors.far_pairs.size() != e.far_field.size())
    throw std::logic_error("save_engine: far_field changed since Engine::setup");
  w.scalar<std::uint64_t>(e.far_field.size());
  for (std::size_t s = 0; s < e.far_field.size(); ++s)
    w.scalar(e.far_field[s].gap), w.scalar(e.far_field[s].every), w.scalar(e.far_age[s]);
  e.for_each_state_array([&](auto& v) { w.array(v); });
}

template <class E>
void load_engine(CheckpointReader& r, E& e) {
  e.particles.for_each_field([&](auto& v) { r.array(v); });
  e.bodies.resize(r.scalar<std::uint64_t>());
  for (auto& b : e.bodies)
    b = r.scalar<std::decay_t<decltype(b)>>();
  e.time = r.scalar<double>(), e.step_count = r.scalar<std::int64_t>();
  e.dt = r.scalar<typename E::real>(), e.skin = r.scalar<typename E::real>();
  e.prune_margin_of_skin = r.scalar<typename E::real>(); // the restored list's margin
  // The restored far field: its shells' split and how many steps their forces have been held.
  const auto shells = r.scalar<std::uint64_t>();
  constexpr std::size_t max_shells = std::decay_t<decltype(e.neighbors)>::max_far_shells;
  if (shells > max_shells)
    throw InputError(fmt::format("the checkpoint holds {} far shells; this build reads at most {}",
                                 shells, max_shells));
  e.far_field.resize(shells), e.far_age.resize(shells);
  for (std::size_t s = 0; s < shells; ++s) {
    e.far_field[s].gap = r.scalar<typename E::real>(), e.far_field[s].every = r.scalar<int>();
    e.far_age[s] = r.scalar<std::int64_t>();
  }
  e.resize_far_state();
  e.for_each_state_array([&](auto& v) { r.array(v); });
}

} // namespace dem::io
