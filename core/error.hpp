#pragma once
// Bad input stops the run with a message that names what is wrong, its value and what is allowed.
#include <fmt/format.h>
#include <stdexcept>
#include <string>

namespace dem {

struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// "key = value is out of range; allowed: range"
template <class V>
[[noreturn]] inline void reject(const std::string& key, const V& value,
                                const std::string& allowed) {
  throw InputError(fmt::format("{} = {} is not allowed; allowed: {}", key, value, allowed));
}

} // namespace dem
