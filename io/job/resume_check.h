// resume_check.h — what --resume refuses before any work: a half-done frame (one with journal
// lines) of an apkg07 sequence with distance carry, other than the run's first frame, cannot be
// finished (its bricks used distances carried from the previous frame, which this run would
// not have). Checked from the journals alone, before any frame is read; the precise rule (carry
// really on for that frame) runs again per frame in run_reconstruct.
#pragma once
#include "engine/fields/field.h"
#include "io/job/settings.h"
#include "io/manifest.h"
#include "io/reconstruct.h"

namespace surfstream {

/// Throws Error(Stage::resume) naming the frame when a frame of `s.frames` (not the first) is
/// incomplete in `m` with a non-empty journal and `field` keeps cross-frame state.
void check_resumable(const ReconstructOptions& o, const JobSettings& s, const FieldMethod& field,
                     const Manifest& m);

}  // namespace surfstream
