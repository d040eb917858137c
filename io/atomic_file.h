// atomic_file.h — crash-safe file replacement: temp file in the same directory, write, fsync,
// rename over the target, fsync the directory. Readers see the old file or the new one, never
// a half-written one. Limits: POSIX only; cost = one fsync of the file plus one of the dir.
#pragma once
#include <cstdint>
#include <filesystem>
#include <functional>
#include <ostream>
#include <span>
#include <string_view>

namespace surfstream {

/// Writes `bytes` to `path` atomically. The temp file is "<name>.tmp.<pid>.<counter>" next to
/// it. On any failure (ENOSPC, EACCES, missing directory, ...) the temp file is removed, the
/// target is left untouched, and Error(Stage::output, "<path>: <strerror>") is thrown.
/// When the data reaches the disk: `now` fsyncs the file and its directory before returning;
/// `deferred` only renames (atomic against a process crash or kill -9) and leaves durability
/// against power loss to a later sync_filesystem() — many chunks, one sync.
enum class Sync { now, deferred };
void write_file_atomic(const std::filesystem::path& path, std::span<const uint8_t> bytes,
                       Sync sync = Sync::now);
/// Flushes every pending write of the filesystem holding `dir` (syncfs).
void sync_filesystem(const std::filesystem::path& dir);
void write_file_atomic(const std::filesystem::path& path, std::string_view text);
/// Streams through `fill` (buffered, no full in-memory copy). If `fill` throws, the temp file is
/// removed and the exception propagates; if the stream reports failure, Error is thrown.
void write_file_atomic(const std::filesystem::path& path,
                       const std::function<void(std::ostream&)>& fill);

/// For libraries that write by file name (OpenVDB): `produce(temp)` writes the temp file (same
/// naming and directory as above), which is then fsynced and renamed over `path`. If `produce`
/// throws, the temp file is removed and the exception propagates.
void write_file_atomic_by_name(const std::filesystem::path& path,
                               const std::function<void(const std::filesystem::path&)>& produce);

/// True for names produced as temp files by write_file_atomic ("<x>.tmp.<pid>.<n>").
bool is_atomic_temp_name(const std::string& filename);

}  // namespace surfstream
