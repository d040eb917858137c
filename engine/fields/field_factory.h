// field_factory.h — builds the field method named by --method from one settings struct.
// Every method's options live here with their defaults and units, so the CLI, the manifest
// parameters and the tests agree on them. Methods: zb05 (zhu_bridson.h), ssp07 (solenthaler.h),
// sph (sph_color.h), anisotropic (anisotropic.h), apkg07 (adams.h); each registers one line in
// field_factory.cpp, its make_*_field in its own file. Lengths are resolved to world units once,
// here (FieldScale); a method's own constructor sees only world units.
#pragma once
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "engine/fields/field.h"

namespace surfstream {

struct FieldOptions {
  std::string method = "zb05";     ///< one of field_methods()
  double particle_radius = 0.0;    ///< r, world units, > 0
  double kernel_radius = 4.0;      ///< support R in multiples of r
  std::optional<double> iso;       ///< overrides the method's default iso

  // ssp07 (solenthaler.h): thresholds on EVmax, the largest eigenvalue of (J + Jᵀ)/2.
  double ssp_t_low = 0.4;   ///< --ssp-t-low: EVmax below this keeps the full radius (f = 1)
  double ssp_t_high = 3.5;  ///< --ssp-t-high: EVmax at or above this removes it (f = 0)

  // sph (sph_color.h): colour field, φ = iso_c − c, iso() = 0; --iso sets iso_c (default 0.6),
  // kernel support h_c = K·r (the CLI's --smoothing-length l sets K = 2l).

  // anisotropic (anisotropic.h, Yu & Turk 2013): colour field with the sph sign convention;
  // smoothing length h = K·r/2, PCA neighbourhood r_i = 2h.
  double aniso_kr = 4.0;           ///< --aniso-kr: max anisotropy σ1/σ_k (dimensionless, ≥ 1)
  double aniso_kn = 0.5;           ///< --aniso-kn: isotropic scale for sparse particles (> 0)
  int aniso_neighbors = -1;        ///< --aniso-neighbors: N_ε, anisotropic when N_i > N_ε; −1: scale-free ⌊N_full/4⌋
  double aniso_lambda = 0.9;       ///< --aniso-lambda: centre smoothing λ ∈ [0, 1]
  double aniso_ks = 1.0 / 0.15;    ///< --aniso-ks: k_s·r_i² (scale-free k_s; interior Σ̃ ≈ I)
  /// --aniso-max-stretch: clamp on every Σ̃ eigenvalue (dimensionless); it bounds the halo
  /// (anisotropic.h). 0 = no clamp beyond Yu & Turk's (halo from the bound aniso_ks).
  double aniso_max_stretch = 0.0;
  /// --aniso-no-compensation sets false: plain Yu & Turk centre smoothing (surface ≈ 2.3 r in).
  bool aniso_compensate = true;
  /// --aniso-compensation-cap: compensation ≤ this × the flat lattice's shift (anisotropic.h).
  double aniso_compensation_cap = 1.0;

  // apkg07 (adams.h, Adams et al. 2007): per-particle distances d_i, φ = |x − x̄| − d̄, iso 0.
  int apkg_sweeps = 2;               ///< --apkg-sweeps: redistancing rounds after the init
  std::optional<double> apkg_d_cap;  ///< --apkg-d-cap: cap on d_i in multiples of r (default K)
  /// Temporal carry of d_i by particle id between frames (AdamsField::begin_frame);
  /// --apkg-no-carry.
  bool apkg_carry = true;
};

/// The world lengths every method derives from: r and the kernel support R = K·r.
struct FieldScale {
  double particle_radius = 0.0;  ///< r, world units
  double support_radius = 0.0;   ///< R = kernel_radius · r, world units
};

/// The registry's entries (kFields, field_factory.cpp), each defined in its method's own file
/// (zhu_bridson.cpp, solenthaler.cpp, sph_color.cpp, anisotropic.cpp, adams.cpp): validates the
/// method's options, builds it in world units and sets its manifest parameters.
std::unique_ptr<FieldMethod> make_zb05_field(const FieldOptions&, const FieldScale&);
std::unique_ptr<FieldMethod> make_ssp07_field(const FieldOptions&, const FieldScale&);
std::unique_ptr<FieldMethod> make_sph_field(const FieldOptions&, const FieldScale&);
std::unique_ptr<FieldMethod> make_anisotropic_field(const FieldOptions&, const FieldScale&);
std::unique_ptr<FieldMethod> make_apkg07_field(const FieldOptions&, const FieldScale&);

/// Names accepted by make_field, in documentation order.
const std::vector<std::string>& field_methods();

/// Throws Error(Stage::settings) for an unknown method or invalid options.
std::unique_ptr<FieldMethod> make_field(const FieldOptions& options);

}  // namespace surfstream
