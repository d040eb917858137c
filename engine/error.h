// error.h — the one exception type surfstream throws for bad input or bad settings.
// Every layer throws `surfstream::Error` with a stage tag and a one-line message; the CLI
// prints "surfstream: <stage>: <message>" and exits 1 (Interrupted: 128 + the signal).
// Programmer errors use assert.
#pragma once
#include <stdexcept>
#include <string>

namespace surfstream {

enum class Stage { settings, input, lattice, field, mesh, encode, output, resume };

inline const char* stage_name(Stage s) {
  switch (s) {
    case Stage::settings: return "settings";
    case Stage::input: return "input";
    case Stage::lattice: return "lattice";
    case Stage::field: return "field";
    case Stage::mesh: return "mesh";
    case Stage::encode: return "encode";
    case Stage::output: return "output";
    case Stage::resume: return "resume";
  }
  return "error";
}

class Error : public std::runtime_error {
 public:
  Error(Stage stage, const std::string& message)
      : std::runtime_error(message), stage_(stage) {}
  Stage stage() const { return stage_; }

 private:
  Stage stage_;
};

/// A job stopped by SIGINT/SIGTERM with its state resumable: the CLI exits 128 + signal().
class Interrupted : public Error {
 public:
  Interrupted(int signal, const std::string& message)
      : Error(Stage::output, message), signal_(signal) {}
  int signal() const { return signal_; }

 private:
  int signal_;
};

}  // namespace surfstream
