// manifest_parameters.h — the output-affecting parameters of a job, as the manifest records and
// hashes them (a resumed or extended run must match them; the frame range is not among them).
// Lengths as the user gave them (multiples of r); the field method adds its own
// (FieldMethod::parameters). Keys added for a new option appear only when it is on, so caches
// made without it keep their hash.
#pragma once
#include <nlohmann/json.hpp>

#include "engine/fields/field.h"
#include "io/reconstruct.h"

namespace surfstream {

nlohmann::json output_parameters(const ReconstructOptions& options, const FieldMethod& field);

}  // namespace surfstream
