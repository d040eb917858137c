// Frame journals. See journal.h.
#include "io/journal.h"

#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <fstream>
#include <unistd.h>
#include <xxhash.h>

#include <nlohmann/json.hpp>

#include "engine/error.h"
#include "engine/particle_bins.h"

namespace surfstream {
namespace fs = std::filesystem;

FrameJournal::FrameJournal(const fs::path& outdir, int64_t frame)
    : outdir_(outdir), path_(outdir / "journal" / (std::to_string(frame) + ".jsonl")) {}

FrameJournal::~FrameJournal() {
  if (fd_ >= 0) ::close(fd_);
}

std::map<uint64_t, JournalEntry> FrameJournal::load_valid() const {
  std::map<uint64_t, JournalEntry> out;
  std::ifstream in(path_);
  std::string line;
  std::vector<uint8_t> bytes;
  while (std::getline(in, line)) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(line);
      JournalEntry e;
      e.brick = {j.at("b")[0].get<int64_t>(), j.at("b")[1].get<int64_t>(),
                 j.at("b")[2].get<int64_t>()};
      if (!j.value("empty", false)) {
        ChunkRecord c;
        c.brick = e.brick;
        c.file = j.at("file").get<std::string>();
        c.vertices = j.at("v").get<uint64_t>();
        c.triangles = j.at("t").get<uint64_t>();
        c.bytes = j.at("n").get<uint64_t>();
        c.xxh64 = std::stoull(j.at("x").get<std::string>(), nullptr, 16);
        for (int k = 0; k < 2; ++k)
          for (int a = 0; a < 3; ++a) c.bbox[k][a] = j.at("bb")[k][a].get<double>();
        // Only an intact chunk counts as done.
        std::ifstream f(outdir_ / c.file, std::ios::binary);
        if (!f) continue;
        bytes.assign(std::istreambuf_iterator<char>(f), {});
        if (bytes.size() != c.bytes || XXH64(bytes.data(), bytes.size(), 0) != c.xxh64) continue;
        e.chunk = c;
      }
      out[pack_index3(e.brick)] = e;
    } catch (const std::exception&) {
      continue;  // a torn or foreign line: that brick is simply redone
    }
  }
  return out;
}

void FrameJournal::append(const JournalEntry& e) {
  if (fd_ < 0) {
    std::error_code ec;
    fs::create_directories(path_.parent_path(), ec);
    fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (fd_ < 0)
      throw Error(Stage::output, path_.string() + ": cannot open journal: " + std::strerror(errno));
  }
  nlohmann::json j = {{"b", {e.brick[0], e.brick[1], e.brick[2]}}};
  if (!e.chunk) {
    j["empty"] = true;
  } else {
    const ChunkRecord& c = *e.chunk;
    j["file"] = c.file;
    j["v"] = c.vertices;
    j["t"] = c.triangles;
    j["n"] = c.bytes;
    j["x"] = hex16(c.xxh64);
    j["bb"] = {{c.bbox[0][0], c.bbox[0][1], c.bbox[0][2]}, {c.bbox[1][0], c.bbox[1][1], c.bbox[1][2]}};
  }
  const std::string line = j.dump() + "\n";
  size_t done = 0;
  while (done < line.size()) {
    ssize_t w = ::write(fd_, line.data() + done, line.size() - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      throw Error(Stage::output, path_.string() + ": journal write failed: " +
                                     std::strerror(w < 0 ? errno : EIO));
    done += size_t(w);
  }
  ++appended_;
}

void FrameJournal::remove() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  std::error_code ec;
  fs::remove(path_, ec);
  fs::remove(path_.parent_path(), ec);  // only when empty
}

}  // namespace surfstream
