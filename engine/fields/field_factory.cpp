// Field method factory. See field_factory.h.
#include "engine/fields/field_factory.h"

#include "engine/error.h"
#include "engine/fields/zhu_bridson.h"

namespace surfstream {

const std::vector<std::string>& field_methods() {
  static const std::vector<std::string> names = {"zb05"};
  return names;
}

std::unique_ptr<FieldMethod> make_field(const FieldOptions& o) {
  const double r = o.particle_radius;
  if (o.method == "zb05") {
    if (o.iso && *o.iso != 0.0)
      throw Error(Stage::settings, "zb05 is a distance field: its iso value is 0");
    return std::make_unique<ZhuBridsonField>(ZhuBridsonSettings{r, o.kernel_radius * r, 0.0});
  }
  std::string known;
  for (const std::string& m : field_methods()) known += (known.empty() ? "" : ", ") + m;
  throw Error(Stage::settings, "unknown --method '" + o.method + "' (available: " + known + ")");
}

}  // namespace surfstream
