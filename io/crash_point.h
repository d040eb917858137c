// crash_point.h — deterministic crash points for the crash-safety tests (tests/cli/,
// bench/crash_matrix.sh). SURFSTREAM_CRASH_AFTER=KIND:N[:SIG] raises SIGKILL (SIG = TERM or
// INT: that signal, once, so the job stops cleanly) at the N-th event of KIND in the process:
// chunks (a chunk file renamed into place), journal (a journal line appended), pass1 (the mesh
// pass stored every raw mesh, before pass 2), manifest / vdb (manifest.json / a .vdb output's
// temp file written, before its rename). Unset: one relaxed load per event.
#pragma once

namespace surfstream {

/// Counts one event of `kind`; at the configured one, raises the configured signal.
void crash_point(const char* kind);

}  // namespace surfstream
