// A relative tolerance, as the tests state theirs. doctest::Approx(x).epsilon(e) passes where
// |a - x| < e (1 + max(|a|, |x|)): its scale of 1 makes that an absolute tolerance of e for values
// far below 1, so a check of an overlap of 1e-5 m "to 0.2%" could not fail. scale(0) leaves
// |a - x| < e max(|a|, |x|) (strictly: an expected 0 needs an exact check instead).
#pragma once

#include <doctest/doctest.h>

namespace dem_test {

inline doctest::Approx within(double expected, double relative) {
  return doctest::Approx(expected).epsilon(relative).scale(0);
}

} // namespace dem_test
