// Field method factory. See field_factory.h.
#include "engine/fields/field_factory.h"

#include <cmath>

#include "engine/error.h"
#include "engine/fields/adams.h"
#include "engine/fields/anisotropic.h"
#include "engine/fields/solenthaler.h"
#include "engine/fields/sph_color.h"
#include "engine/fields/zhu_bridson.h"

namespace surfstream {

const std::vector<std::string>& field_methods() {
  static const std::vector<std::string> names = {"zb05", "ssp07", "sph", "anisotropic", "apkg07"};
  return names;
}

std::unique_ptr<FieldMethod> make_field(const FieldOptions& o) {
  const double r = o.particle_radius;
  if (o.method == "zb05") {
    if (o.iso && *o.iso != 0.0)
      throw Error(Stage::settings, "zb05 is a distance field: its iso value is 0");
    return std::make_unique<ZhuBridsonField>(ZhuBridsonSettings{r, o.kernel_radius * r, 0.0});
  }
  if (o.method == "ssp07") {
    if (o.iso && *o.iso != 0.0)
      throw Error(Stage::settings, "ssp07 is a distance field: its iso value is 0");
    return std::make_unique<SolenthalerField>(
        SolenthalerSettings{r, o.kernel_radius * r, o.ssp_t_low, o.ssp_t_high, 0.0});
  }
  if (o.method == "apkg07") {
    if (o.iso && *o.iso != 0.0)
      throw Error(Stage::settings, "apkg07 is a distance field: its iso value is 0");
    const double cap = o.apkg_d_cap.value_or(o.kernel_radius);
    if (!(cap > 0.0) || !std::isfinite(cap))
      throw Error(Stage::settings, "--apkg-d-cap must be positive and finite");
    AdamsSettings a;
    a.particle_radius = r;
    a.support_radius = o.kernel_radius * r;
    a.sweeps = o.apkg_sweeps;
    a.d_cap = cap * r;
    return std::make_unique<AdamsField>(a);
  }
  // Colour-field support h_c in world units: 2·l·r when --smoothing-length is given, else K·r.
  auto color_support = [&]() {
    if (o.smoothing_length) {
      if (!(*o.smoothing_length > 0.0) || !std::isfinite(*o.smoothing_length))
        throw Error(Stage::settings, "--smoothing-length must be positive and finite");
      return 2.0 * *o.smoothing_length * r;
    }
    return o.kernel_radius * r;
  };
  if (o.method == "sph")
    return std::make_unique<SphColorField>(SphColorSettings{r, color_support(), o.iso.value_or(0.6)});
  if (o.method == "anisotropic") {
    AnisotropicSettings a;
    a.particle_radius = r;
    a.h = 0.5 * color_support();
    // 1/2, the boundary level of a normalised colour, once the centres keep the boundary in
    // place; Yu & Turk's plain smoothing keeps sph's 0.6 (the old output).
    a.iso_color = o.iso.value_or(o.aniso_compensate ? 0.5 : 0.6);
    a.k_r = o.aniso_kr;
    a.k_n = o.aniso_kn;
    a.n_eps = o.aniso_neighbors;
    a.lambda = o.aniso_lambda;
    a.kappa = o.aniso_ks;
    a.max_stretch = o.aniso_max_stretch;
    a.compensate = o.aniso_compensate;
    return std::make_unique<AnisotropicField>(a);
  }
  std::string known;
  for (const std::string& m : field_methods()) known += (known.empty() ? "" : ", ") + m;
  throw Error(Stage::settings, "unknown --method '" + o.method + "' (available: " + known + ")");
}

}  // namespace surfstream
