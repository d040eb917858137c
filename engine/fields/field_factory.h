// field_factory.h — builds the field method named by --method from one settings struct.
// Every method's options live here with their defaults and units, so the CLI, the manifest
// parameters and the tests agree on them. Methods: zb05 (zhu_bridson.h).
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
};

/// Names accepted by make_field, in documentation order.
const std::vector<std::string>& field_methods();

/// Throws Error(Stage::settings) for an unknown method or invalid options.
std::unique_ptr<FieldMethod> make_field(const FieldOptions& options);

}  // namespace surfstream
