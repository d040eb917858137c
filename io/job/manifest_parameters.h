// manifest_parameters.h — the output-affecting parameters of a job, as the manifest records and
// hashes them (a resumed or extended run must match them; the frame range is not among them).
// Lengths as the user gave them (multiples of r); the field method adds its own
// (FieldMethod::parameters). Keys added for a new option appear only when it is on, so caches
// made without it keep their hash.
#pragma once
#include <nlohmann/json.hpp>

#include "engine/brick_plan.h"
#include "engine/fields/field.h"
#include "io/manifest.h"
#include "io/reconstruct.h"

namespace surfstream {

/// --temporal's settings as the manifest records them (also hashed into its state files).
nlohmann::json temporal_parameters(const ReconstructOptions& options);

/// Hash of the parameters the carried cross-frame state depends on (what filters and keeps
/// particles; not the lattice or brick size): the header of OUTDIR/state files.
uint64_t carried_state_hash(const ReconstructOptions& options);
/// --spray's parameters (mode, N, link distance in r, hysteresis K), as the manifest records them.
nlohmann::json spray_parameters(const ReconstructOptions& options);

nlohmann::json output_parameters(const ReconstructOptions& options, const FieldMethod& field);

/// The manifest's header for the job: units, up axis, fps, lattice, brick size, method and
/// output_parameters.
ManifestHeader manifest_header(const ReconstructOptions& options, const BrickPlan& plan,
                               const FieldMethod& field);

}  // namespace surfstream
