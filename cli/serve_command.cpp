// `surfstream serve`: see serve_command.h.
#include "cli/serve_command.h"

#include <pthread.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <thread>

#include "engine/error.h"
#include "io/cache_server.h"

#ifndef SURFSTREAM_VIEWER_SOURCE_DIR
#define SURFSTREAM_VIEWER_SOURCE_DIR ""
#endif

namespace surfstream {
namespace fs = std::filesystem;

namespace {

fs::path find_viewer_dir(const std::string& explicit_dir) {
  if (!explicit_dir.empty()) return explicit_dir;
  if (const char* env = std::getenv("SURFSTREAM_VIEWER_DIR"); env && *env) return env;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path installed = exe.parent_path().parent_path() / "share/surfstream/viewer";
    if (fs::is_regular_file(installed / "files.txt", ec)) return installed;
  }
  return SURFSTREAM_VIEWER_SOURCE_DIR;
}

}  // namespace

void add_serve_command(CLI::App& parent, ServeCommand& cmd) {
  cmd.app = parent.add_subcommand(
      "serve", "serve the web player and one cache over HTTP (read-only; loopback by default)");
  cmd.app->add_option("OUTDIR", cmd.outdir, "cache directory")->required();
  cmd.app->add_option("--port", cmd.port, "TCP port (0 = any free port, printed) (8000)")
      ->check(CLI::Range(0, 65535));
  cmd.app->add_option("--bind", cmd.bind,
                      "listen address (127.0.0.1; 0.0.0.0 exposes the cache to the network)");
  cmd.app->add_option("--viewer", cmd.viewer,
                      "the player's directory (default: $SURFSTREAM_VIEWER_DIR, then "
                      "<exe>/../share/surfstream/viewer, then the source tree's viewer/)");
}

int run_serve(const ServeCommand& cmd) {
  CacheServerOptions o;
  o.cache_dir = cmd.outdir;
  o.viewer_dir = find_viewer_dir(cmd.viewer);
  o.bind = cmd.bind;
  o.port = cmd.port;
  CacheServer server(o);
  const auto missing = server.missing_player_files();
  if (!missing.empty())
    std::fprintf(stderr,
                 "surfstream serve: warning: %zu player file(s) missing in %s (first: %s); run "
                 "`npm ci --prefix viewer` in the source tree\n",
                 missing.size(), o.viewer_dir.string().c_str(), missing.front().c_str());

  // SIGINT/SIGTERM are blocked in every thread (the server's pool inherits the mask) and taken
  // by one waiter thread, which stops the server.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  sigset_t old;
  pthread_sigmask(SIG_BLOCK, &set, &old);
  const int port = server.bind();
  std::atomic<bool> done{false};
  std::atomic<int> got{0};
  std::thread waiter([&] {
    const timespec tick{0, 200 * 1000 * 1000};
    while (!done) {
      const int s = sigtimedwait(&set, nullptr, &tick);
      if (s == SIGINT || s == SIGTERM) {
        got = s;
        server.stop();
        return;
      }
    }
  });
  const bool any = cmd.bind == "0.0.0.0" || cmd.bind == "::";
  const std::string host = any ? "127.0.0.1" : (cmd.bind.find(':') != std::string::npos
                                                    ? "[" + cmd.bind + "]"
                                                    : cmd.bind);
  std::printf("surfstream serve: http://%s:%d/  (cache %s, player %s; Ctrl-C stops)\n",
              host.c_str(), port, fs::absolute(o.cache_dir).string().c_str(),
              o.viewer_dir.string().c_str());
  if (any)
    std::printf("surfstream serve: warning: bound to %s: every host on the network can read "
                "this cache\n",
                cmd.bind.c_str());
  std::fflush(stdout);
  server.run();
  done = true;
  waiter.join();
  pthread_sigmask(SIG_SETMASK, &old, nullptr);
  if (got) std::printf("surfstream serve: stopped (%s)\n", got == SIGINT ? "SIGINT" : "SIGTERM");
  return 0;
}

}  // namespace surfstream
