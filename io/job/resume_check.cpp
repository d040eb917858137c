// The up-front resume check. See resume_check.h.
#include "io/job/resume_check.h"

#include "engine/error.h"
#include "io/journal.h"

namespace surfstream {

void check_resumable(const ReconstructOptions& o, const JobSettings& s, const FieldMethod& field,
                     const Manifest& m) {
  // A method keeps cross-frame state exactly when it asks memory for it (given particle ids).
  if (!o.resume || s.frames.size() < 2 || field.frame_state_bytes(1, true) == 0) return;
  for (size_t i = 1; i < s.frames.size(); ++i) {
    const int64_t index = s.frames[i].first;
    const FrameRecord* f = m.find_frame(index);
    if (f && f->complete) continue;
    if (FrameJournal(o.outdir, index).load_valid().empty()) continue;
    throw Error(Stage::resume,
                "cannot resume frame " + std::to_string(index) +
                    " of an apkg07 sequence mid-frame (checked before any work): its bricks used "
                    "distances carried from the previous frame; remove the partial frame's "
                    "journal (OUTDIR/journal/" +
                    std::to_string(index) + ".jsonl) or rerun with --overwrite");
  }
}

}  // namespace surfstream
