// cache_server.h — `surfstream serve`: a read-only HTTP server (cpp-httplib) for the web player
// (viewer/) and one chunk cache. Serves only the player's files (listed in VIEWER/files.txt) at
// "/" and, under "/cache/", manifest.json plus every file the manifest lists (any "file" string
// inside its frames); everything else is 404, malformed paths ('..', '.', empty or absolute
// segments, backslashes) 400; GET/HEAD only, range requests, no listing, Host checked against
// DNS rebinding when bound to loopback. GET /cache/@batch?f=A&f=B…: listed cache files
// concatenated (sizes in X-Surfstream-Sizes), one request for many chunks. Cost: one file read
// per file; manifest reloaded when its size or mtime changes.
#pragma once
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

namespace surfstream {

struct CacheServerOptions {
  std::filesystem::path cache_dir;   ///< OUTDIR holding manifest.json
  std::filesystem::path viewer_dir;  ///< the player: files.txt, index.html, node_modules/three/…
  std::string bind = "127.0.0.1";    ///< listen address
  int port = 8000;                   ///< 0 = any free port
};

/// Where a request path leads: status 200 with the file and its MIME type, or 400/404.
struct ServedFile {
  int status = 404;
  std::filesystem::path file;
  std::string mime;
};

/// The MIME type served for a file name (by extension; application/octet-stream otherwise).
std::string mime_type(const std::string& name);

/// Player files listed in `viewer_dir`/files.txt (one relative path per line, '#' comments).
/// Throws Error(Stage::settings) when files.txt is missing or lists an unsafe path.
std::vector<std::string> read_player_file_list(const std::filesystem::path& viewer_dir);

class CacheServer {
 public:
  /// Reads and validates the manifest and the player's file list; throws Error on failure.
  explicit CacheServer(const CacheServerOptions& o);
  ~CacheServer();
  CacheServer(const CacheServer&) = delete;
  CacheServer& operator=(const CacheServer&) = delete;

  /// The decision for a (percent-decoded) request path, without any socket.
  ServedFile resolve(const std::string& path);
  /// A batch request's files (relative to the cache, as in the manifest), each resolved as
  /// "/cache/" + name: all 200, else the first failing status (400/404; 413 beyond kMaxBatch
  /// names or kMaxBatchBytes in all: the player then fetches those chunks one by one).
  /// `bytes`, when given, gets the files' total size.
  std::vector<ServedFile> resolve_batch(const std::vector<std::string>& names, int& status,
                                        uint64_t* bytes = nullptr);
  static constexpr size_t kMaxBatch = 256;
  static constexpr uint64_t kMaxBatchBytes = 64ull << 20;
  /// Batch bodies held at once across all requests (beyond: 503, the player fetches singly).
  static constexpr uint64_t kMaxBatchBytesInFlight = 2 * kMaxBatchBytes;
  /// Player files listed but absent on disk (e.g. node_modules not installed).
  std::vector<std::string> missing_player_files() const;

  /// Binds; returns the port (the chosen one for port 0). Throws Error(Stage::output).
  int bind();
  /// Serves until stop() (blocking; call bind() first).
  void run();
  /// Thread-safe; makes run() return.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace surfstream
