// libFuzzer target for the case-file readers: any bytes go through toml++ and then through the
// shear cell's key table and the collide readers (materials, pair overrides, lubrication). The
// claim: every input either parses and validates, or is refused with toml::parse_error or
// dem::InputError. Any other exception, a crash, or a sanitizer report is a defect.
#include "drivers/case_input.hpp"
#include "drivers/shear_params.hpp"

#include <cstddef>
#include <cstdint>
#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  toml::table root;
  try {
    root = toml::parse(text);
  } catch (const toml::parse_error&) {
    return 0;
  }
  try {
    auto p = dem::shear::default_params();
    dem::shear::apply_table(p, root, "fuzz");
    dem::shear::complete(p);
  } catch (const dem::InputError&) {
  }
  try {
    const auto mats = dem::input::materials(root);
    dem::input::pair_overrides(root, mats);
    if (const auto* t = root["lubrication"].as_table())
      dem::input::lubrication<double>(*t, "[lubrication]");
    if (const auto* arr = dem::input::array_of_tables(root, "particle"))
      for (const auto& node : *arr) {
        const auto& t = *node.as_table();
        dem::input::vec3(t, "[[particle]]", "position", std::array<double, 3>{});
        dem::input::number(t, "[[particle]]", "radius", 1e-3);
        dem::input::text(t, "[[particle]]", "material", std::string("default"));
      }
  } catch (const dem::InputError&) {
  }
  return 0;
}
