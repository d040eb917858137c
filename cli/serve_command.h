// serve_command.h — the `surfstream serve` subcommand: options, the player directory lookup
// (--viewer, $SURFSTREAM_VIEWER_DIR, <exe>/../share/surfstream/viewer, the source tree's viewer/),
// the URL line, and a clean stop on SIGINT/SIGTERM (exit 0). Server: io/cache_server.h.
#pragma once
#include <CLI/CLI.hpp>
#include <string>

namespace surfstream {

struct ServeCommand {
  std::string outdir, bind = "127.0.0.1", viewer;
  int port = 8000;
  CLI::App* app = nullptr;
};

/// Adds the subcommand to `parent`; `cmd` must outlive the parse.
void add_serve_command(CLI::App& parent, ServeCommand& cmd);
/// Runs the server until SIGINT/SIGTERM; returns the exit code. Throws Error on bad setup.
int run_serve(const ServeCommand& cmd);

}  // namespace surfstream
