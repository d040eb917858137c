// The persisted cross-frame state store. See carried_state.h.
#include "io/job/carried_state.h"

#include <xxhash.h>
#include <zstd.h>

#include <cstring>
#include <exception>
#include <fstream>
#include <iterator>

#include "engine/error.h"
#include "io/atomic_file.h"
#include "io/manifest.h"

namespace surfstream {
namespace fs = std::filesystem;
namespace {

constexpr char kMagic[8] = {'S', 'S', 'S', 'T', 'A', 'T', 'E', '1'};
constexpr uint32_t kVersion = 1;
// magic, version, frame, params hash, raw size, compressed size, xxh64 of the compressed bytes
constexpr size_t kHeaderBytes = 8 + 4 + 8 + 8 + 8 + 8 + 8;

template <class T>
void put(std::vector<uint8_t>& out, T v) {
  const size_t at = out.size();
  out.resize(at + sizeof(T));
  std::memcpy(out.data() + at, &v, sizeof(T));
}

template <class T>
T get(std::span<const uint8_t> in, size_t& at, const std::string& what) {
  if (at + sizeof(T) > in.size()) throw Error(Stage::resume, what + ": truncated state file");
  T v;
  std::memcpy(&v, in.data() + at, sizeof(T));
  at += sizeof(T);
  return v;
}

}  // namespace

uint64_t CarriedState::raw_bytes() const {
  uint64_t n = 0;
  for (const auto& [name, bytes] : sections) n += name.size() + bytes.size() + 12;
  return n;
}

fs::path carried_state_path(const fs::path& outdir, int64_t frame) {
  return outdir / kStateDirName / ("frame_" + std::to_string(frame) + ".state");
}

std::vector<uint8_t> encode_carried_state(const CarriedState& s) {
  std::vector<uint8_t> raw;
  raw.reserve(s.raw_bytes() + 4);
  put<uint32_t>(raw, uint32_t(s.sections.size()));
  for (const auto& [name, bytes] : s.sections) {
    put<uint32_t>(raw, uint32_t(name.size()));
    raw.insert(raw.end(), name.begin(), name.end());
    put<uint64_t>(raw, uint64_t(bytes.size()));
    raw.insert(raw.end(), bytes.begin(), bytes.end());
  }
  std::vector<uint8_t> z(ZSTD_compressBound(raw.size()));
  const size_t zn = ZSTD_compress(z.data(), z.size(), raw.data(), raw.size(), 3);
  if (ZSTD_isError(zn))
    throw Error(Stage::output, std::string("state compression failed: ") + ZSTD_getErrorName(zn));
  z.resize(zn);
  std::vector<uint8_t> out;
  out.reserve(kHeaderBytes + zn);
  out.resize(8);
  std::memcpy(out.data(), kMagic, 8);
  put<uint32_t>(out, kVersion);
  put<int64_t>(out, s.frame);
  put<uint64_t>(out, s.params_hash);
  put<uint64_t>(out, uint64_t(raw.size()));
  put<uint64_t>(out, uint64_t(zn));
  put<uint64_t>(out, XXH64(z.data(), z.size(), 0));
  out.insert(out.end(), z.begin(), z.end());
  return out;
}

CarriedState decode_carried_state(std::span<const uint8_t> in, const std::string& what) {
  if (in.size() < kHeaderBytes || std::memcmp(in.data(), kMagic, 8) != 0)
    throw Error(Stage::resume, what + ": not a surfstream state file (damaged header)");
  size_t at = 8;
  CarriedState s;
  if (get<uint32_t>(in, at, what) != kVersion)
    throw Error(Stage::resume, what + ": unsupported state file version");
  s.frame = get<int64_t>(in, at, what);
  s.params_hash = get<uint64_t>(in, at, what);
  const uint64_t raw_n = get<uint64_t>(in, at, what);
  const uint64_t zn = get<uint64_t>(in, at, what);
  const uint64_t h = get<uint64_t>(in, at, what);
  if (zn != in.size() - kHeaderBytes)
    throw Error(Stage::resume, what + ": truncated state file (" + std::to_string(in.size()) +
                                  " bytes, header says " + std::to_string(kHeaderBytes + zn) + ")");
  const uint8_t* z = in.data() + kHeaderBytes;
  if (XXH64(z, zn, 0) != h)
    throw Error(Stage::resume, what + ": corrupt state file (xxh64 " + hex16(XXH64(z, zn, 0)) +
                                  ", header says " + hex16(h) + ")");
  std::vector<uint8_t> raw(raw_n);
  const size_t got = ZSTD_decompress(raw.data(), raw.size(), z, zn);
  if (ZSTD_isError(got) || got != raw_n)
    throw Error(Stage::resume, what + ": corrupt state file (zstd payload)");
  std::span<const uint8_t> r(raw);
  size_t p = 0;
  const uint32_t count = get<uint32_t>(r, p, what);
  for (uint32_t i = 0; i < count; ++i) {
    const uint32_t len = get<uint32_t>(r, p, what);
    if (p + len > r.size()) throw Error(Stage::resume, what + ": corrupt state file (section)");
    std::string name(reinterpret_cast<const char*>(r.data() + p), len);
    p += len;
    const uint64_t n = get<uint64_t>(r, p, what);
    if (p + n > r.size()) throw Error(Stage::resume, what + ": corrupt state file (section)");
    s.sections[name].assign(r.begin() + p, r.begin() + p + n);
    p += n;
  }
  return s;
}

uint64_t write_carried_state(const fs::path& outdir, const CarriedState& s) {
  const fs::path p = carried_state_path(outdir, s.frame);
  std::error_code ec;
  fs::create_directories(p.parent_path(), ec);
  if (ec) throw Error(Stage::output, p.parent_path().string() + ": " + ec.message());
  const std::vector<uint8_t> bytes = encode_carried_state(s);
  write_file_atomic(p, bytes, Sync::now);
  return bytes.size();
}

CarriedState read_carried_state(const fs::path& outdir, int64_t frame, uint64_t params_hash) {
  const fs::path p = carried_state_path(outdir, frame);
  std::ifstream f(p, std::ios::binary);
  if (!f)
    throw Error(Stage::resume, p.string() + ": state of completed frame " + std::to_string(frame) +
                                  " is missing; cannot resume a --temporal job without it "
                                  "(rerun without --resume)");
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)),
                                   std::istreambuf_iterator<char>());
  CarriedState s = decode_carried_state(bytes, p.string());
  if (s.frame != frame)
    throw Error(Stage::resume, p.string() + ": state file holds frame " + std::to_string(s.frame));
  if (s.params_hash != params_hash)
    throw Error(Stage::resume, p.string() + ": state file was written with other parameters");
  return s;
}

namespace {
// Removes the entries of OUTDIR/state whose file name `gone` selects.
template <class Gone>
void remove_carried_states_if(const fs::path& outdir, Gone&& gone) {
  const fs::path dir = outdir / kStateDirName;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  std::vector<fs::path> list;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (gone(e.path().filename().string())) list.push_back(e.path());
  for (const fs::path& p : list) fs::remove(p, ec);
}
}  // namespace

void remove_other_carried_states(const fs::path& outdir, int64_t keep) {
  const std::string keep_name = carried_state_path(outdir, keep).filename().string();
  remove_carried_states_if(outdir, [&](const std::string& n) {
    return n != keep_name && n.rfind("frame_", 0) == 0;
  });
}

void remove_older_carried_states(const fs::path& outdir, int64_t keep) {
  remove_carried_states_if(outdir, [&](const std::string& n) {
    constexpr size_t kPre = 6, kSuf = 6;  // "frame_", ".state"
    if (n.size() <= kPre + kSuf || n.rfind("frame_", 0) != 0 ||
        n.compare(n.size() - kSuf, kSuf, ".state") != 0)
      return false;
    const std::string num = n.substr(kPre, n.size() - kPre - kSuf);
    size_t used = 0;
    long long k = 0;
    try {
      k = std::stoll(num, &used);
    } catch (const std::exception&) {
      return false;
    }
    return used == num.size() && k < keep;
  });
}

}  // namespace surfstream
