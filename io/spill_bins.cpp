// Spill bins. See spill_bins.h.
//
// Frame layout (little endian): magic "SSP1", u32 count, u32 flags (1 = ids, 2 = velocity,
// 4 = density), u32 raw size, u32 compressed size, u64 brick key, u64 xxh64 of the raw
// (shuffled) payload, then the zstd frame. The raw payload is byte-shuffled over the float
// arrays x, y, z[, vx, vy, vz][, density]: all their bytes 0, then bytes 1, ... then the 8 byte
// planes of the ids. Shuffling puts the slowly varying exponent bytes together.
#include "io/spill_bins.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <unistd.h>
#include <xxhash.h>
#include <zstd.h>

#include "engine/error.h"

namespace surfstream {
namespace fs = std::filesystem;

namespace {

constexpr uint32_t kMagic = 0x31505353;  // "SSP1"
struct FrameHeader {
  uint32_t magic, count, flags, raw_size, comp_size;
  uint64_t key, hash;
};
constexpr size_t kHeaderBytes = 4 * 5 + 8 * 2;

void put32(uint8_t* p, uint32_t v) { std::memcpy(p, &v, 4); }
void put64(uint8_t* p, uint64_t v) { std::memcpy(p, &v, 8); }
uint32_t get32(const uint8_t* p) { uint32_t v; std::memcpy(&v, p, 4); return v; }
uint64_t get64(const uint8_t* p) { uint64_t v; std::memcpy(&v, p, 8); return v; }

uint32_t flags_of(AttributeSet a) {
  return (a.id ? 1u : 0u) | (a.velocity ? 2u : 0u) | (a.density ? 4u : 0u);
}

AttributeSet set_of(uint32_t flags) { return {bool(flags & 1), bool(flags & 2), bool(flags & 4)}; }

void shuffle(const LatticeParticles& p, AttributeSet carried, std::vector<uint8_t>& out) {
  const bool ids = carried.id;
  const size_t n = p.size();
  out.resize(n * lattice_particle_bytes(carried));
  std::vector<const float*> arr = {p.x.data(), p.y.data(), p.z.data()};
  if (carried.velocity) arr.insert(arr.end(), {p.vx.data(), p.vy.data(), p.vz.data()});
  if (carried.density) arr.push_back(p.density.data());
  uint8_t* o = out.data();
  for (int b = 0; b < 4; ++b)
    for (const float* a : arr) {
      const uint8_t* src = reinterpret_cast<const uint8_t*>(a);
      for (size_t i = 0; i < n; ++i) *o++ = src[4 * i + b];
    }
  if (ids) {
    const uint8_t* src = reinterpret_cast<const uint8_t*>(p.id.data());
    for (int b = 0; b < 8; ++b)
      for (size_t i = 0; i < n; ++i) *o++ = src[8 * i + b];
  }
}

void unshuffle(const uint8_t* in, size_t n, AttributeSet carried, LatticeParticles& p) {
  const bool ids = carried.id;
  const size_t base = p.size();
  p.x.resize(base + n);
  p.y.resize(base + n);
  p.z.resize(base + n);
  if (ids) p.id.resize(base + n);
  std::vector<float*> arr = {p.x.data() + base, p.y.data() + base, p.z.data() + base};
  if (carried.velocity) {
    p.vx.resize(base + n);
    p.vy.resize(base + n);
    p.vz.resize(base + n);
    arr.insert(arr.end(), {p.vx.data() + base, p.vy.data() + base, p.vz.data() + base});
  }
  if (carried.density) {
    p.density.resize(base + n);
    arr.push_back(p.density.data() + base);
  }
  for (int b = 0; b < 4; ++b)
    for (float* a : arr) {
      uint8_t* dst = reinterpret_cast<uint8_t*>(a);
      for (size_t i = 0; i < n; ++i) dst[4 * i + b] = *in++;
    }
  if (ids) {
    uint8_t* dst = reinterpret_cast<uint8_t*>(p.id.data() + base);
    for (int b = 0; b < 8; ++b)
      for (size_t i = 0; i < n; ++i) dst[8 * i + b] = *in++;
  }
}

[[noreturn]] void io_fail(const fs::path& p, const std::string& what, int err) {
  throw Error(Stage::output, p.string() + ": " + what + ": " + std::strerror(err) +
                                 (err == ENOSPC ? " (the work directory's disk is full; use "
                                                  "--work-dir elsewhere)"
                                                : ""));
}

}  // namespace

SpillBins::SpillBins(const BrickPlan& plan, const SpillSettings& s, AttributeSet carried)
    : plan_(plan), settings_(s), carried_(carried) {
  cctx_ = ZSTD_createCCtx();
}

SpillBins::~SpillBins() {
  for (int fd : segment_fds_) ::close(fd);
  ZSTD_freeCCtx(static_cast<ZSTD_CCtx*>(cctx_));
  if (!settings_.keep_work) cleanup();
}

void SpillBins::cleanup() {
  release_quantities();  // closes (and removes) the quantities' spill files first
  if (work_created_ && !settings_.keep_work) {
    std::error_code ec;
    for (int i = 0; i < int(segment_fds_.size()); ++i)
      fs::remove(settings_.work_dir / ("segment_" + std::to_string(i) + ".ssp"), ec);
    fs::remove(settings_.work_dir, ec);  // only if empty: never deletes a user's files
  }
}

void SpillBins::add(const float* x, const float* y, const float* z, const int64_t* id,
                    size_t n) {
  std::vector<uint64_t> keys(n);
  home_brick_keys(plan_, x, y, z, n, keys.data());
  add(x, y, z, id, n, keys.data());
}

void SpillBins::add(const float* x, const float* y, const float* z, const int64_t* id, size_t n,
                    const uint64_t* keys) {
  ParticleSpan s;
  s.x = x;
  s.y = y;
  s.z = z;
  s.id = id;
  s.size = n;
  add_span(s, keys);
}

void SpillBins::add(const LatticeParticles& block, const uint64_t* keys) {
  std::vector<uint64_t> own;
  if (!keys) {
    own.resize(block.size());
    home_brick_keys(plan_, block.x.data(), block.y.data(), block.z.data(), block.size(),
                    own.data());
    keys = own.data();
  }
  add_span(span_of(block), keys);
}

void SpillBins::add_span(const ParticleSpan& s, const uint64_t* keys) {
  const float *x = s.x, *y = s.y, *z = s.z;
  const int64_t* id = s.id;
  const size_t n = s.size;
  const size_t bpp = bytes_per_particle();
  // Inputs are usually spatially coherent: consecutive particles mostly share a bin, so each
  // run of equal keys costs one hash lookup and one range append per array (bins_ never
  // rehashes away a live reference: unordered_map keeps element addresses stable). Buffers are
  // counted by capacity, so the budget bounds what is really allocated.
  for (size_t i = 0; i < n;) {
    const uint64_t key = keys[i];
    size_t j = i + 1;
    while (j < n && keys[j] == key) ++j;
    Bin& b = bins_[key];
    const size_t cap0 = b.buffer.x.capacity();
    b.buffer.x.insert(b.buffer.x.end(), x + i, x + j);
    b.buffer.y.insert(b.buffer.y.end(), y + i, y + j);
    b.buffer.z.insert(b.buffer.z.end(), z + i, z + j);
    if (carried_.id) {
      if (id) b.buffer.id.insert(b.buffer.id.end(), id + i, id + j);
      else b.buffer.id.resize(b.buffer.id.size() + (j - i), 0);
    }
    auto put = [&](std::vector<float>& dst, const float* src) {
      if (src) dst.insert(dst.end(), src + i, src + j);
      else dst.resize(dst.size() + (j - i), 0.f);
    };
    if (carried_.velocity) {
      put(b.buffer.vx, s.vx);
      put(b.buffer.vy, s.vy);
      put(b.buffer.vz, s.vz);
    }
    if (carried_.density) put(b.buffer.density, s.density);
    b.total += j - i;
    buffered_ += (b.buffer.x.capacity() - cap0) * bpp;
    i = j;
  }
  stats_.particles += n;
  stats_.buffer_high_water = std::max(stats_.buffer_high_water, buffered_);
  if (buffered_ > settings_.buffer_budget) {
    // Flush the largest buffers until half the budget is free.
    std::vector<std::pair<size_t, uint64_t>> sizes;
    for (auto& [k, b] : bins_)
      if (b.buffer.size()) sizes.push_back({b.buffer.x.capacity(), k});
    std::sort(sizes.begin(), sizes.end(), std::greater<>());
    for (auto& [sz, k] : sizes) {
      if (buffered_ <= settings_.buffer_budget / 2) break;
      flush(k, bins_[k]);
    }
  }
}

void SpillBins::flush(uint64_t key, Bin& bin) {
  const size_t n = bin.buffer.size();
  if (n == 0) return;
  if (!work_created_) {
    std::error_code ec;
    fs::create_directories(settings_.work_dir, ec);
    if (ec) throw Error(Stage::output, settings_.work_dir.string() +
                                           ": cannot create work directory: " + ec.message());
    work_created_ = true;
  }
  if (segment_fds_.empty() || segment_size_ >= settings_.segment_bytes) {
    fs::path p = settings_.work_dir / ("segment_" + std::to_string(segment_fds_.size()) + ".ssp");
    int fd = ::open(p.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) io_fail(p, "cannot create spill segment", errno);
    segment_fds_.push_back(fd);
    segment_size_ = 0;
  }
  shuffle(bin.buffer, carried_, scratch_);
  const size_t bound = ZSTD_compressBound(scratch_.size());
  packed_.resize(kHeaderBytes + bound);
  const size_t c = ZSTD_compressCCtx(static_cast<ZSTD_CCtx*>(cctx_), packed_.data() + kHeaderBytes,
                                     bound, scratch_.data(), scratch_.size(),
                                     settings_.zstd_level);
  if (ZSTD_isError(c)) throw Error(Stage::output, std::string("zstd: ") + ZSTD_getErrorName(c));
  uint8_t* h = packed_.data();
  put32(h, kMagic);
  put32(h + 4, uint32_t(n));
  put32(h + 8, flags_of(carried_));
  put32(h + 12, uint32_t(scratch_.size()));
  put32(h + 16, uint32_t(c));
  put64(h + 20, key);
  put64(h + 28, XXH64(scratch_.data(), scratch_.size(), 0));
  const size_t total = kHeaderBytes + c;
  const int fd = segment_fds_.back();
  size_t done = 0;
  while (done < total) {
    ssize_t w = ::pwrite(fd, packed_.data() + done, total - done, off_t(segment_size_ + done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      io_fail(settings_.work_dir / ("segment_" + std::to_string(segment_fds_.size() - 1) + ".ssp"),
              "spill write failed", w < 0 ? errno : EIO);
    done += size_t(w);
  }
  bin.extents.push_back({uint32_t(segment_fds_.size() - 1), segment_size_, total, uint32_t(n)});
  segment_size_ += total;
  stats_.flushes += 1;
  stats_.frames += 1;
  stats_.raw_bytes += scratch_.size();
  stats_.spilled_bytes += total;
  buffered_ -= bin.buffer.x.capacity() * bytes_per_particle();
  bin.buffer = LatticeParticles{};
}

uint64_t SpillBins::finish(uint64_t resident_budget) {
  if (buffered_ > resident_budget) {
    std::vector<std::pair<size_t, uint64_t>> sizes;
    for (auto& [k, b] : bins_)
      if (b.buffer.size()) sizes.push_back({b.buffer.x.capacity(), k});
    std::sort(sizes.begin(), sizes.end(), std::greater<>());
    for (auto& [sz, k] : sizes) {
      if (buffered_ <= resident_budget) break;
      flush(k, bins_[k]);
    }
  }
  resident_ = buffered_;
  // Bricks: every brick within reach of a non-empty bin; the largest possible gather.
  const int64_t reach = plan_.brick_reach();
  std::vector<uint64_t> cand;
  for (auto& [k, b] : bins_) {
    stats_.max_bin = std::max(stats_.max_bin, b.total);
    Index3 c = unpack_index3(k);
    for (int64_t dz = -reach; dz <= reach; ++dz)
      for (int64_t dy = -reach; dy <= reach; ++dy)
        for (int64_t dx = -reach; dx <= reach; ++dx)
          cand.push_back(pack_index3({c[0] + dx, c[1] + dy, c[2] + dz}));
  }
  std::sort(cand.begin(), cand.end());
  cand.erase(std::unique(cand.begin(), cand.end()), cand.end());
  bricks_.clear();
  for (uint64_t k : cand) {
    Index3 c = unpack_index3(k);
    bricks_.push_back(c);
    size_t g = 0;
    for (int64_t dz = -reach; dz <= reach; ++dz)
      for (int64_t dy = -reach; dy <= reach; ++dy)
        for (int64_t dx = -reach; dx <= reach; ++dx) {
          auto it = bins_.find(pack_index3({c[0] + dx, c[1] + dy, c[2] + dz}));
          if (it != bins_.end()) g += it->second.total;
        }
    stats_.max_gather = std::max(stats_.max_gather, g);
  }
  stats_.bins = bins_.size();
  bin_keys_.clear();
  bin_keys_.reserve(bins_.size());
  for (auto& [k, b] : bins_) bin_keys_.push_back(k);
  std::sort(bin_keys_.begin(), bin_keys_.end());
  return resident_;
}

std::shared_ptr<const LatticeParticles> SpillBins::load_extents(uint64_t key,
                                                                const Bin& bin) const {
  {
    std::lock_guard<std::mutex> lock(cache_mutex_);
    auto it = cache_.find(key);
    if (it != cache_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second.second);
      return it->second.first;
    }
  }
  auto out = std::make_shared<LatticeParticles>();
  std::vector<uint8_t> comp, raw;
  for (const Extent& e : bin.extents) {
    const fs::path seg = settings_.work_dir / ("segment_" + std::to_string(e.segment) + ".ssp");
    comp.resize(e.size);
    size_t done = 0;
    while (done < e.size) {
      ssize_t r = ::pread(segment_fds_[e.segment], comp.data() + done, e.size - done,
                          off_t(e.offset + done));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) throw Error(Stage::input, seg.string() + ": spill read failed at byte " +
                                                std::to_string(e.offset));
      done += size_t(r);
    }
    const uint8_t* h = comp.data();
    auto corrupt = [&](const char* what) {
      return Error(Stage::input, seg.string() + ": corrupt spill frame at byte " +
                                     std::to_string(e.offset) + " (" + what + ")");
    };
    if (e.size < kHeaderBytes || get32(h) != kMagic) throw corrupt("bad header");
    const uint32_t count = get32(h + 4), flags = get32(h + 8), raw_size = get32(h + 12),
                   comp_size = get32(h + 16);
    if (count != e.count || get64(h + 20) != key || comp_size + kHeaderBytes != e.size ||
        flags != flags_of(carried_) ||
        uint64_t(raw_size) != uint64_t(count) * lattice_particle_bytes(set_of(flags)))
      throw corrupt("header does not match the index");
    raw.resize(raw_size);
    const size_t d = ZSTD_decompress(raw.data(), raw.size(), h + kHeaderBytes, comp_size);
    if (ZSTD_isError(d) || d != raw_size) throw corrupt("zstd");
    if (XXH64(raw.data(), raw.size(), 0) != get64(h + 28)) throw corrupt("checksum mismatch");
    unshuffle(raw.data(), count, carried_, *out);
  }
  const uint64_t bytes = out->size() * bytes_per_particle();
  std::lock_guard<std::mutex> lock(cache_mutex_);
  ++decoded_;
  auto it = cache_.find(key);
  if (it != cache_.end()) return it->second.first;
  lru_.push_front(key);
  cache_[key] = {out, lru_.begin()};
  cache_bytes_ += bytes;
  while (cache_bytes_ > settings_.cache_budget && lru_.size() > 1) {
    uint64_t victim = lru_.back();
    lru_.pop_back();
    auto v = cache_.find(victim);
    cache_bytes_ -= v->second.first->size() * bytes_per_particle();
    cache_.erase(v);
  }
  cache_high_ = std::max(cache_high_, cache_bytes_);
  return out;
}

SpillStats SpillBins::stats() const {
  SpillStats s = stats_;
  std::lock_guard<std::mutex> lock(cache_mutex_);
  s.cache_high_water = cache_high_;
  s.decoded_frames = decoded_;
  return s;
}

ParticleSpan SpillBins::bin(size_t i, BinHold& hold) const {
  // A bin's storage order: its spilled extents in order, then its resident buffer (fixed once
  // binning has finished: finish() only moves buffers to new extents at the end).
  const uint64_t key = bin_keys_[i];
  const Bin& b = bins_.at(key);
  ParticleSpan s;
  if (b.extents.empty()) {
    s = span_of(b.buffer);
  } else {
    auto spilled = load_extents(key, b);
    if (b.buffer.size() == 0) {
      s = span_of(*spilled);
      hold.push_back(std::move(spilled));
    } else {
      auto m = std::make_shared<LatticeParticles>(*spilled);
      m->x.insert(m->x.end(), b.buffer.x.begin(), b.buffer.x.end());
      m->y.insert(m->y.end(), b.buffer.y.begin(), b.buffer.y.end());
      m->z.insert(m->z.end(), b.buffer.z.begin(), b.buffer.z.end());
      m->id.insert(m->id.end(), b.buffer.id.begin(), b.buffer.id.end());
      m->vx.insert(m->vx.end(), b.buffer.vx.begin(), b.buffer.vx.end());
      m->vy.insert(m->vy.end(), b.buffer.vy.begin(), b.buffer.vy.end());
      m->vz.insert(m->vz.end(), b.buffer.vz.begin(), b.buffer.vz.end());
      m->density.insert(m->density.end(), b.buffer.density.begin(), b.buffer.density.end());
      s = span_of(*m);
      hold.push_back(std::move(m));
    }
  }
  attach_quantities(i, s, hold);
  return s;
}

void SpillBins::release_particles() {
  release_quantities();
  for (auto& [key, bin] : bins_) bin.buffer = LatticeParticles();
  std::lock_guard<std::mutex> lock(cache_mutex_);
  cache_.clear();
  lru_.clear();
  cache_bytes_ = 0;
}

}  // namespace surfstream
