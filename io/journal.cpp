// Frame journals. See journal.h.
#include "io/journal.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fcntl.h>
#include <fstream>
#include <stdexcept>
#include <unistd.h>
#include <xxhash.h>

#include <nlohmann/json.hpp>

#include "engine/error.h"
#include "engine/particle_bins.h"
#include "io/chunk_cache.h"

namespace surfstream {
namespace fs = std::filesystem;

FrameJournal::FrameJournal(const fs::path& outdir, int64_t frame, const std::string& tag)
    : outdir_(outdir),
      path_(outdir / "journal" / (std::to_string(frame) + tag + ".jsonl")),
      frame_(frame) {}

FrameJournal::~FrameJournal() {
  if (fd_ >= 0) ::close(fd_);
}

namespace {

// Typed reads of a journal line's numbers: a value of another type (a float where an integer
// belongs: converting it would be undefined) makes the line foreign.
int64_t journal_int(const nlohmann::json& v) {
  if (!v.is_number_integer() || (v.is_number_unsigned() && v.get<uint64_t>() > (1u << 20)))
    throw std::invalid_argument("journal: not a brick index");
  const int64_t i = v.get<int64_t>();
  if (i < -(int64_t(1) << 20) || i > (int64_t(1) << 20))
    throw std::invalid_argument("journal: brick index out of range");
  return i;
}

uint64_t journal_count(const nlohmann::json& v) {
  if (!v.is_number_unsigned()) throw std::invalid_argument("journal: not a count");
  return v.get<uint64_t>();
}

/// Counts, size, hash and bbox of a chunk or level-of-detail line ("v", "t", "n", "x", "bb").
template <class Record>
void read_counts(const nlohmann::json& j, Record& c) {
  c.vertices = journal_count(j.at("v"));
  c.triangles = journal_count(j.at("t"));
  c.bytes = journal_count(j.at("n"));
  c.xxh64 = std::stoull(j.at("x").get<std::string>(), nullptr, 16);
  for (int k = 0; k < 2; ++k)
    for (int a = 0; a < 3; ++a) c.bbox[k][a] = j.at("bb").at(k).at(a).get<double>();
}

}  // namespace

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
      const nlohmann::json& b = j.at("b");
      if (!b.is_array() || b.size() != 3) continue;
      for (int a = 0; a < 3; ++a) e.brick[a] = journal_int(b[a]);
      if (!j.value("empty", false)) {
        ChunkRecord c;
        c.brick = e.brick;
        c.file = j.at("file").get<std::string>();
        read_counts(j, c);
        // Only the brick's own chunk file (a line naming another file, e.g. one outside the
        // cache, is foreign), with a finite bbox, intact, counts as done.
        if (c.file != chunk_file_name(frame_, e.brick)) continue;
        if (auto l = j.find("lod"); l != j.end())
          for (const nlohmann::json& jl : *l) {
            LodRecord r;
            r.level = int(c.lod.size() + 1);
            r.file = lod_file_name(frame_, e.brick, r.level);
            read_counts(jl, r);
            r.error_dx = jl.at("e").get<double>();
            c.lod.push_back(std::move(r));
          }
        bool finite = true;
        for (const auto& corner : c.bbox)
          for (double x : corner) finite = finite && std::isfinite(x);
        if (!finite) continue;
        auto intact = [&](const std::string& file, uint64_t n, uint64_t x) {
          std::ifstream f(outdir_ / file, std::ios::binary);
          if (!f) return false;
          bytes.assign(std::istreambuf_iterator<char>(f), {});
          return bytes.size() == n && XXH64(bytes.data(), bytes.size(), 0) == x;
        };
        bool ok = intact(c.file, c.bytes, c.xxh64);
        for (const LodRecord& r : c.lod) ok = ok && intact(r.file, r.bytes, r.xxh64);
        if (!ok) continue;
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
    if (!c.lod.empty()) {  // levels 1..N in order (their files are lod_file_name)
      nlohmann::json jl = nlohmann::json::array();
      for (const LodRecord& r : c.lod)
        jl.push_back({{"v", r.vertices}, {"t", r.triangles}, {"n", r.bytes}, {"x", hex16(r.xxh64)},
                      {"bb", {{r.bbox[0][0], r.bbox[0][1], r.bbox[0][2]},
                              {r.bbox[1][0], r.bbox[1][1], r.bbox[1][2]}}},
                      {"e", r.error_dx}});
      j["lod"] = std::move(jl);
    }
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
