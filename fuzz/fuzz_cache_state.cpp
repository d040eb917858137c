// libFuzzer target, structure-aware: the cache's own state files, built from the input by
// FuzzedDataProvider rather than parsed from it, so most inputs are near-valid.
//  * manifest: a Manifest (header, frames, quantizations, attributes, chunk records with paths
//    good and bad) → to_json, then up to 4 edits of the JSON tree (a key removed, a value
//    replaced by another type, an extreme number, a bad string) → manifest.json →
//    read_manifest. Accepted: chunk paths relative and without "..", frames sorted by unique
//    index, every number finite (lattice Δx > 0), and to_json → from_json reproduces it.
//  * journal: a frame's journal of lines (intact, stale hash, another brick's file, paths out
//    of the cache, non-finite boxes, torn and garbage lines) over a few real chunk files →
//    FrameJournal::load_valid. Every entry it returns is its brick's own intact file.
#include <fuzzer/FuzzedDataProvider.h>
#include <xxhash.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>

#include "fuzz_common.h"
#include "fuzz_manifest_check.h"
#include "io/chunk_cache.h"
#include "engine/particle_bins.h"
#include "io/journal.h"
#include "io/manifest.h"

using namespace surfstream;
namespace fs = std::filesystem;

namespace {

[[noreturn]] void fail(const std::string& what) {
  std::fprintf(stderr, "fuzz_cache_state: invariant violated: %s\n", what.c_str());
  std::abort();
}

const fs::path& dir() {
  static const fs::path d = fuzz::scratch_dir("state");
  return d;
}

double pick_double(FuzzedDataProvider& p) {
  switch (p.ConsumeIntegralInRange<int>(0, 7)) {
    case 0: return 0.0;
    case 1: return -1.0;
    case 2: return 1e300;
    case 3: return std::numeric_limits<double>::infinity();
    case 4: return std::numeric_limits<double>::quiet_NaN();
    case 5: return std::numeric_limits<double>::denorm_min();
    default: return p.ConsumeFloatingPointInRange<double>(-1e4, 1e4);
  }
}

Index3 pick_brick(FuzzedDataProvider& p) {
  return {p.ConsumeIntegralInRange<int64_t>(-3, 3), p.ConsumeIntegralInRange<int64_t>(-3, 3),
          p.ConsumeIntegralInRange<int64_t>(-3, 3)};
}

std::string pick_file(FuzzedDataProvider& p, int64_t frame, const Index3& b) {
  switch (p.ConsumeIntegralInRange<int>(0, 6)) {
    case 0: return "../outside.drc";
    case 1: return "/etc/passwd";
    case 2: return "frames/../../x.drc";
    case 3: return chunk_file_name(frame, pick_brick(p));  // maybe another brick's
    case 4: return p.ConsumeRandomLengthString(40);
    default: return chunk_file_name(frame, b);
  }
}

Manifest build_manifest(FuzzedDataProvider& p) {
  Manifest m;
  m.header.lattice.dx = p.ConsumeBool() ? 0.005 : pick_double(p);
  for (double& a : m.header.lattice.anchor) a = p.ConsumeBool() ? 0.0 : pick_double(p);
  m.header.brick_cells = p.ConsumeIntegralInRange<int>(-2, 300);
  m.header.method = p.ConsumeBool() ? "zb05" : p.ConsumeRandomLengthString(12);
  if (p.ConsumeBool()) m.header.fps = pick_double(p);
  if (p.ConsumeBool()) m.header.units = p.ConsumeRandomLengthString(4);
  if (p.ConsumeBool()) m.header.up_axis = p.ConsumeBool() ? "y" : p.ConsumeRandomLengthString(3);
  m.header.parameters["radius"] = pick_double(p);
  const int frames = p.ConsumeIntegralInRange<int>(0, 3);
  for (int f = 0; f < frames; ++f) {
    FrameRecord fr;
    fr.index = p.ConsumeIntegralInRange<int64_t>(-2, 5);
    fr.complete = p.ConsumeBool();
    fr.source = p.ConsumeRandomLengthString(16);
    fr.particles = p.ConsumeIntegral<uint64_t>();
    if (p.ConsumeBool()) {
      Quantization q;
      for (float& o : q.origin) o = float(pick_double(p));
      q.range = float(pick_double(p));
      q.bits = p.ConsumeIntegralInRange<int>(-1, 32);
      q.step = float(pick_double(p));
      fr.quantization = q;
    }
    if (p.ConsumeBool()) {
      AttributeQuantization a;
      a.name = p.ConsumeBool() ? "velocity" : p.ConsumeRandomLengthString(8);
      a.components = p.ConsumeIntegralInRange<int>(0, 4);
      for (float& o : a.origin) o = float(pick_double(p));
      a.range = float(pick_double(p));
      a.bits = p.ConsumeIntegralInRange<int>(0, 31);
      fr.attributes.push_back(a);
    }
    const int chunks = p.ConsumeIntegralInRange<int>(0, 3);
    for (int c = 0; c < chunks; ++c) {
      ChunkRecord r;
      r.brick = pick_brick(p);
      r.file = pick_file(p, fr.index, r.brick);
      r.vertices = p.ConsumeIntegral<uint64_t>();
      r.triangles = p.ConsumeIntegral<uint64_t>();
      r.bytes = p.ConsumeIntegral<uint64_t>();
      r.xxh64 = p.ConsumeIntegral<uint64_t>();
      for (auto& corner : r.bbox)
        for (double& x : corner) x = p.ConsumeBool() ? 0.5 : pick_double(p);
      fr.chunks.push_back(r);
    }
    if (p.ConsumeBool()) fr.empty_bricks.push_back(pick_brick(p));
    m.frames.push_back(fr);
  }
  return m;
}

nlohmann::json pick_value(FuzzedDataProvider& p) {
  switch (p.ConsumeIntegralInRange<int>(0, 7)) {
    case 0: return nullptr;
    case 1: return p.ConsumeRandomLengthString(12);
    case 2: return -1;
    case 3: return 1e308;
    case 4: return nlohmann::json::array();
    case 5: return nlohmann::json::object();
    case 6: return std::numeric_limits<uint64_t>::max();
    default: return p.ConsumeIntegral<int64_t>();
  }
}

// One edit at a path chosen by the input: remove the key/element or replace the value.
void edit(FuzzedDataProvider& p, nlohmann::json& j) {
  nlohmann::json* node = &j;
  for (int depth = 0; depth < 6 && (node->is_object() || node->is_array()) && !node->empty();
       ++depth) {
    if (p.ConsumeIntegralInRange<int>(0, 3) == 0) break;
    const size_t i = p.ConsumeIntegralInRange<size_t>(0, node->size() - 1);
    auto it = node->begin();
    std::advance(it, i);
    if (p.ConsumeIntegralInRange<int>(0, 4) == 0) {
      node->erase(it);
      return;
    }
    node = &*it;
  }
  *node = pick_value(p);
}

bool finite_quantization(const Quantization& q) {
  bool ok = std::isfinite(q.range) && std::isfinite(q.step);
  for (float o : q.origin) ok = ok && std::isfinite(o);
  return ok;
}

void check_manifest(const Manifest& m) {
  if (!(m.header.lattice.dx > 0) || !std::isfinite(m.header.lattice.dx)) fail("lattice dx");
  for (double a : m.header.lattice.anchor)
    if (!std::isfinite(a)) fail("lattice anchor not finite");
  for (size_t f = 0; f < m.frames.size(); ++f) {
    const FrameRecord& fr = m.frames[f];
    if (f && !(m.frames[f - 1].index < fr.index)) fail("frames not sorted by unique index");
    if (fr.quantization && !finite_quantization(*fr.quantization)) fail("quantization not finite");
    for (const AttributeQuantization& a : fr.attributes) {
      if (!std::isfinite(a.range)) fail("attribute range not finite");
      for (float o : a.origin)
        if (!std::isfinite(o)) fail("attribute origin not finite");
    }
    for (const ChunkRecord& c : fr.chunks) {
      const fs::path file(c.file);
      if (c.file.empty() || file.is_absolute()) fail("chunk path absolute or empty: " + c.file);
      for (const auto& part : file)
        if (part == "..") fail("chunk path leaves the cache: " + c.file);
      for (const auto& corner : c.bbox)
        for (double x : corner)
          if (!std::isfinite(x)) fail("chunk bbox not finite");
    }
  }
  fuzz::check_manifest_round_trip(m);
}

void fuzz_manifest(FuzzedDataProvider& p) {
  nlohmann::json j;
  to_json(j, build_manifest(p));
  const int edits = p.ConsumeIntegralInRange<int>(0, 4);
  for (int e = 0; e < edits; ++e) edit(p, j);
  std::string text = j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  if (p.ConsumeBool() && !text.empty())  // a torn write
    text.resize(p.ConsumeIntegralInRange<size_t>(0, text.size()));
  const fs::path path = dir() / kManifestFileName;
  std::ofstream(path, std::ios::binary | std::ios::trunc) << text;
  Manifest m;
  try {
    m = read_manifest(path);
  } catch (const Error&) {
    return;
  }
  check_manifest(m);
}

void fuzz_journal(FuzzedDataProvider& p) {
  const int64_t frame = p.ConsumeIntegralInRange<int64_t>(0, 2);
  fs::remove_all(dir() / "frames");
  fs::remove_all(dir() / "journal");
  // A few real chunk files (random bytes).
  const int files = p.ConsumeIntegralInRange<int>(0, 4);
  std::vector<std::pair<Index3, std::string>> real;
  for (int i = 0; i < files; ++i) {
    const Index3 b = pick_brick(p);
    const std::string bytes = p.ConsumeRandomLengthString(64);
    const fs::path f = dir() / chunk_file_name(frame, b);
    fs::create_directories(f.parent_path());
    std::ofstream(f, std::ios::binary | std::ios::trunc) << bytes;
    real.emplace_back(b, bytes);
  }
  std::string text;
  const int lines = p.ConsumeIntegralInRange<int>(0, 8);
  for (int l = 0; l < lines; ++l) {
    const int kind = p.ConsumeIntegralInRange<int>(0, 5);
    if (kind == 0) {  // garbage (maybe a torn line)
      text += p.ConsumeRandomLengthString(48);
      if (p.ConsumeBool()) text += "\n";
      continue;
    }
    Index3 b = pick_brick(p);
    std::string bytes;
    if (!real.empty() && kind <= 3) {
      const auto& r = real[p.ConsumeIntegralInRange<size_t>(0, real.size() - 1)];
      b = r.first;
      bytes = r.second;
    }
    nlohmann::json j = {{"b", {b[0], b[1], b[2]}}};
    if (kind == 5) {
      j["empty"] = true;
    } else {
      j["file"] = pick_file(p, frame, b);
      j["v"] = p.ConsumeIntegralInRange<uint64_t>(0, 10);
      j["t"] = p.ConsumeIntegralInRange<uint64_t>(0, 10);
      const bool stale = p.ConsumeBool();
      j["n"] = uint64_t(bytes.size()) + (stale && p.ConsumeBool() ? 1 : 0);
      j["x"] = hex16(XXH64(bytes.data(), bytes.size(), 0) ^ (stale && p.ConsumeBool() ? 1 : 0));
      j["bb"] = {{0.0, 0.0, 0.0}, {1.0, 1.0, p.ConsumeBool() ? 1.0 : pick_double(p)}};
    }
    if (p.ConsumeIntegralInRange<int>(0, 5) == 0) edit(p, j);
    text += j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    if (l + 1 < lines || p.ConsumeBool()) text += "\n";
  }
  fs::create_directories(dir() / "journal");
  std::ofstream(dir() / "journal" / (std::to_string(frame) + ".jsonl"),
                std::ios::binary | std::ios::trunc)
      << text;
  FrameJournal journal(dir(), frame);
  const std::map<uint64_t, JournalEntry> got = journal.load_valid();
  for (const auto& [key, e] : got) {
    if (key != pack_index3(e.brick)) fail("journal entry under another brick's key");
    if (!e.chunk) continue;
    const ChunkRecord& c = *e.chunk;
    if (c.file != chunk_file_name(frame, e.brick)) fail("journal accepted a foreign file: " + c.file);
    if (c.brick != e.brick) fail("journal record's brick differs");
    for (const auto& corner : c.bbox)
      for (double x : corner)
        if (!std::isfinite(x)) fail("journal bbox not finite");
    std::ifstream f(dir() / c.file, std::ios::binary);
    const std::string bytes{std::istreambuf_iterator<char>(f), {}};
    if (bytes.size() != c.bytes || XXH64(bytes.data(), bytes.size(), 0) != c.xxh64)
      fail("journal accepted a chunk that does not match");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  FuzzedDataProvider p(data, size);
  if (p.ConsumeBool())
    fuzz_manifest(p);
  else
    fuzz_journal(p);
  return 0;
}
