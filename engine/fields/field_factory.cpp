// Field method factory and registry. See field_factory.h.
#include "engine/fields/field_factory.h"

#include "engine/error.h"

namespace surfstream {
namespace {

struct FieldEntry {
  const char* name;
  std::unique_ptr<FieldMethod> (*make)(const FieldOptions&, const FieldScale&);
};

/// The registry, in documentation order: one line per method.
constexpr FieldEntry kFields[] = {
    {"zb05", make_zb05_field},
    {"ssp07", make_ssp07_field},
    {"sph", make_sph_field},
    {"anisotropic", make_anisotropic_field},
    {"apkg07", make_apkg07_field},
};

}  // namespace

const std::vector<std::string>& field_methods() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (const FieldEntry& e : kFields) v.push_back(e.name);
    return v;
  }();
  return names;
}

std::unique_ptr<FieldMethod> make_field(const FieldOptions& o) {
  const FieldScale scale{o.particle_radius, o.kernel_radius * o.particle_radius};
  for (const FieldEntry& e : kFields)
    if (o.method == e.name) return e.make(o, scale);
  std::string known;
  for (const std::string& m : field_methods()) known += (known.empty() ? "" : ", ") + m;
  throw Error(Stage::settings, "unknown --method '" + o.method + "' (available: " + known + ")");
}

}  // namespace surfstream
