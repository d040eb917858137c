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
#include <span>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <sys/mman.h>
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

/// A byte buffer that grows without zero-filling (the flush scratch is overwritten anyway).
struct ByteBuffer {
  std::unique_ptr<uint8_t[]> bytes;
  size_t size = 0, capacity = 0;
  uint8_t* data() { return bytes.get(); }
  void resize(size_t n) {  // keeps the first min(size, n) bytes
    if (n > capacity) {
      const size_t cap = std::max(n, 2 * capacity);
      std::unique_ptr<uint8_t[]> b(new uint8_t[cap]);
      if (size) std::memcpy(b.get(), bytes.get(), size);
      bytes = std::move(b);
      capacity = cap;
    }
    size = n;
  }
};

/// Writes p's shuffled payload (p.size() · lattice_particle_bytes(carried) bytes) to `out`.
void shuffle(const LatticeParticles& p, AttributeSet carried, uint8_t* out) {
  const bool ids = carried.id;
  const size_t n = p.size();
  std::vector<const float*> arr = {p.x.data(), p.y.data(), p.z.data()};
  if (carried.velocity) arr.insert(arr.end(), {p.vx.data(), p.vy.data(), p.vz.data()});
  if (carried.density) arr.push_back(p.density.data());
  uint8_t* o = out;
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

/// Unshuffles n particles into the arrays at `floats` (x, y, z[, vx, vy, vz][, density]: the
/// carried ones, in that order) and `id` (when carried).
void unshuffle_to(const uint8_t* in, size_t n, std::span<float* const> floats, int64_t* id) {
  for (int b = 0; b < 4; ++b)
    for (float* a : floats) {
      uint8_t* dst = reinterpret_cast<uint8_t*>(a);
      for (size_t i = 0; i < n; ++i) dst[4 * i + b] = *in++;
    }
  if (id) {
    uint8_t* dst = reinterpret_cast<uint8_t*>(id);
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

/// Raw bytes of one flush task's batch of bins: large enough for zstd and one pwrite per batch,
/// small enough that a flush splits into several tasks.
constexpr uint64_t kBatchBytes = 1ull << 20;

}  // namespace

struct SpillBins::Compressor {
  ZSTD_CCtx* cctx = ZSTD_createCCtx();
  ByteBuffer shuffled, packed;
  ~Compressor() { ZSTD_freeCCtx(cctx); }
  uint64_t bytes() const { return shuffled.capacity + packed.capacity; }
};

struct SpillBins::FlushJob {
  // 40 B: a flush detaches thousands of bins at once (every bin with a buffer when a spilled
  // frame's binning ends: 30k at 100M particles), so a resident buffer is held out of line.
  struct Entry {
    uint64_t key;
    Chunk* head = nullptr;       // binning: the detached chain ...
    Chunk* tail = nullptr;
    uint32_t n = 0, chunks = 0;
    std::unique_ptr<LatticeParticles> particles;  // ... or, after finish(), a resident buffer
  };
  std::vector<Entry> bins;       // released once compressed
  std::vector<FrameRef> frames;  // in the order of `bins`
  uint64_t raw_bytes = 0, spilled_bytes = 0;
};

constexpr size_t kChunkParticles = 32;
constexpr size_t kSlabBytes = size_t(1) << 20;

/// Anonymous mappings of decoded bins, outside the malloc heap. In the heap, the decoded
/// cache's churn of 4–60 KB blocks over a long frame fragmented it: at 100M particles the heap
/// held 21–29 MB of free memory (10 MB at 10M), most of the growth of the peak RSS with the
/// input size. A mapping's pages go back to the system when it is unmapped. Released mappings
/// are kept for reuse up to `cap` bytes (a bin's successor is usually within a page or two of
/// its size), which saves the map/unmap calls and the page faults of the next decodes.
class SpillBins::MappingPool {
 public:
  explicit MappingPool(uint64_t cap) : cap_(cap) {}
  MappingPool(const MappingPool&) = delete;
  MappingPool& operator=(const MappingPool&) = delete;
  ~MappingPool() {
    for (auto& [bytes, p] : free_) ::munmap(p, bytes);
  }
  /// A mapping of at least `bytes` (whole pages; at most a quarter more when reused), and its
  /// size.
  std::pair<void*, size_t> get(size_t bytes) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = free_.lower_bound(bytes);
      if (it != free_.end() && it->first <= bytes + bytes / 4) {
        std::pair<void*, size_t> out{it->second, it->first};
        held_ -= it->first;
        free_.erase(it);
        return out;
      }
    }
    void* p = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED)
      throw Error(Stage::input, "spill: cannot map " + std::to_string(bytes) +
                                    " bytes for a decoded bin: " + std::strerror(errno));
    return {p, bytes};
  }
  void put(void* p, size_t bytes) noexcept {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (held_ + bytes <= cap_) {
        free_.emplace(bytes, p);
        held_ += bytes;
        return;
      }
    }
    ::munmap(p, bytes);
  }
  uint64_t cap() const { return cap_; }

 private:
  std::mutex mutex_;
  std::multimap<size_t, void*> free_;
  uint64_t held_ = 0;
  const uint64_t cap_;
};

/// A decoded spilled bin in a mapping of the pool, given back when the last holder lets go of
/// it. Layout: the carried float arrays (x, y, z[, vx, vy, vz][, density]), then the ids, each
/// starting on an 8-byte boundary.
struct SpillBins::DecodedBin {
  std::shared_ptr<MappingPool> pool;
  void* block = nullptr;
  size_t bytes = 0;  ///< mapped bytes (whole pages): what the cache charges
  ParticleSpan span;
  DecodedBin() = default;
  DecodedBin(const DecodedBin&) = delete;
  DecodedBin& operator=(const DecodedBin&) = delete;
  ~DecodedBin() {
    if (block) pool->put(block, bytes);
  }
};

SpillBins::SpillBins(const BrickPlan& plan, const SpillSettings& s, AttributeSet carried)
    : plan_(plan),
      settings_(s),
      carried_(carried),
      mappings_(std::make_shared<MappingPool>(s.cache_budget / 16)) {
  nfloat_ = 3 + (carried_.velocity ? 3 : 0) + (carried_.density ? 1 : 0);
  size_t off = (sizeof(Chunk) + 15) / 16 * 16;
  for (int a = 0; a < nfloat_; ++a) {
    array_offset_[a] = off;
    off += 4 * kChunkParticles;
  }
  array_offset_[nfloat_] = off;  // ids (8-byte aligned: kChunkParticles is a multiple of 2)
  if (carried_.id) off += 8 * kChunkParticles;
  chunk_bytes_ = (off + 15) / 16 * 16;
}

SpillBins::Chunk* SpillBins::take_chunk() {
  // Only add() takes chunks: from its own stack, refilled with everything the flush tasks gave
  // back (one lock per refill), or from a new slab. The stacks hold pointers, so taking a chunk
  // does not read its memory.
  if (route_free_.empty()) {
    {
      std::lock_guard<std::mutex> lock(chunk_mutex_);
      route_free_.swap(free_chunks_);
    }
    if (route_free_.empty()) {
      const size_t per_slab = std::max<size_t>(1, kSlabBytes / chunk_bytes_);
      std::unique_ptr<uint8_t[]> slab(new uint8_t[per_slab * chunk_bytes_]);
      for (size_t i = per_slab; i-- > 0;)
        route_free_.push_back(reinterpret_cast<Chunk*>(slab.get() + i * chunk_bytes_));
      slab_bytes_ += per_slab * chunk_bytes_;
      std::lock_guard<std::mutex> lock(chunk_mutex_);
      slabs_.push_back(std::move(slab));
    }
  }
  Chunk* c = route_free_.back();
  route_free_.pop_back();
  c->next = nullptr;
  c->n = 0;
  return c;
}

void SpillBins::give_chain(Chunk* head, Chunk* /*tail*/) {
  if (!head) return;
  std::lock_guard<std::mutex> lock(chunk_mutex_);
  for (Chunk* c = head; c;) {
    Chunk* next = c->next;
    free_chunks_.push_back(c);
    c = next;
  }
}

void SpillBins::shuffle_chain(const Chunk* head, size_t n, uint8_t* out) const {
  // One pass over the chain: each element's bytes go to their planes (plane b of array a
  // starts at (b·arrays + a)·n; the ids' 8 planes follow the floats' 4·nfloat_).
  const size_t nf = size_t(nfloat_);
  size_t pos = 0;
  for (const Chunk* c = head; c; c = c->next) {
    const uint32_t cn = c->n;
    for (size_t a = 0; a < nf; ++a) {
      uint32_t v[kChunkParticles];
      std::memcpy(v, array_of(c, int(a)), 4 * cn);
      uint8_t* o0 = out + (0 * nf + a) * n + pos;
      uint8_t* o1 = out + (1 * nf + a) * n + pos;
      uint8_t* o2 = out + (2 * nf + a) * n + pos;
      uint8_t* o3 = out + (3 * nf + a) * n + pos;
      for (uint32_t i = 0; i < cn; ++i) {
        o0[i] = uint8_t(v[i]);
        o1[i] = uint8_t(v[i] >> 8);
        o2[i] = uint8_t(v[i] >> 16);
        o3[i] = uint8_t(v[i] >> 24);
      }
    }
    if (carried_.id) {
      uint64_t v[kChunkParticles];
      std::memcpy(v, array_of(c, nfloat_), 8 * cn);
      uint8_t* base = out + 4 * nf * n + pos;
      for (int b = 0; b < 8; ++b) {
        uint8_t* o = base + size_t(b) * n;
        for (uint32_t i = 0; i < cn; ++i) o[i] = uint8_t(v[i] >> (8 * b));
      }
    }
    pos += cn;
  }
}

void SpillBins::chain_to_particles(const Chunk* head, size_t n, LatticeParticles& out) const {
  std::vector<float>* arr[7] = {&out.x, &out.y, &out.z, nullptr, nullptr, nullptr, nullptr};
  int k = 3;
  if (carried_.velocity) {
    arr[k++] = &out.vx;
    arr[k++] = &out.vy;
    arr[k++] = &out.vz;
  }
  if (carried_.density) arr[k++] = &out.density;
  for (int a = 0; a < nfloat_; ++a) {
    arr[a]->reserve(n);
    for (const Chunk* c = head; c; c = c->next) {
      const float* src = reinterpret_cast<const float*>(array_of(c, a));
      arr[a]->insert(arr[a]->end(), src, src + c->n);
    }
  }
  if (carried_.id) {
    out.id.reserve(n);
    for (const Chunk* c = head; c; c = c->next) {
      const int64_t* src = reinterpret_cast<const int64_t*>(array_of(c, nfloat_));
      out.id.insert(out.id.end(), src, src + c->n);
    }
  }
}

SpillBins::~SpillBins() noexcept {
  try {
    flush_tasks_.wait();
  } catch (...) {  // a failed flush was reported by drain() already, or nobody is left to tell
  }
  for (int fd : segment_fds_) ::close(fd);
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

void SpillBins::note_high_water() {
  // While binning the slabs are what the buffers allocate (in flight included); afterwards
  // the resident arrays. The binning map's nodes (the bin table while binning) count too.
  const uint64_t buffers = std::max<uint64_t>(slab_bytes_.load(), buffered_ + in_flight_.load());
  const uint64_t table = uint64_t(bins_.size()) * (sizeof(Bin) + 3 * sizeof(void*));
  stats_.buffer_high_water = std::max(stats_.buffer_high_water, buffers + scratch_.load() + table);
}

void SpillBins::add_span(const ParticleSpan& s, const uint64_t* keys) {
  if (!keys_.empty() || !resident_bins_.empty())
    throw Error(Stage::input, "spill bins: add() after finish()");
  const float *x = s.x, *y = s.y, *z = s.z;
  const int64_t* id = s.id;
  const size_t n = s.size;
  // Inputs are usually spatially coherent: consecutive particles mostly share a bin, so each
  // run of equal keys costs one hash lookup (bins_ never rehashes away a live reference:
  // unordered_map keeps element addresses stable) and a few chunk-sized copies per array.
  // Buffers are counted by chunk, so the budget bounds what is really allocated.
  const float* src[7] = {x, y, z, nullptr, nullptr, nullptr, nullptr};
  int k = 3;
  if (carried_.velocity) {
    src[k++] = s.vx;
    src[k++] = s.vy;
    src[k++] = s.vz;
  }
  if (carried_.density) src[k++] = s.density;
  uint64_t last_key = 0;
  Bin* last = nullptr;
  for (size_t i = 0; i < n;) {
    const uint64_t key = keys[i];
    size_t j = i + 1;
    while (j < n && keys[j] == key) ++j;
    if (!last || key != last_key) {
      last = &bins_[key];
      last_key = key;
    }
    Bin& b = *last;
    for (size_t p = i; p < j;) {
      if (!b.tail || b.tail->n == kChunkParticles) {
        Chunk* c = take_chunk();
        if (b.tail) b.tail->next = c;
        else b.head = c;
        b.tail = c;
        ++b.chunks;
        buffered_ += chunk_bytes_;
      }
      Chunk* c = b.tail;
      const size_t m = std::min<size_t>(kChunkParticles - c->n, j - p);
      for (int a = 0; a < nfloat_; ++a) {
        float* dst = reinterpret_cast<float*>(array_of(c, a)) + c->n;
        if (src[a]) std::memcpy(dst, src[a] + p, m * 4);
        else std::memset(dst, 0, m * 4);
      }
      if (carried_.id) {
        int64_t* dst = reinterpret_cast<int64_t*>(array_of(c, nfloat_)) + c->n;
        if (id) std::memcpy(dst, id + p, m * 8);
        else std::memset(dst, 0, m * 8);
      }
      c->n += uint32_t(m);
      p += m;
    }
    b.buffered += uint32_t(j - i);
    b.total += j - i;
    i = j;
  }
  stats_.particles += n;
  note_high_water();
  // At 2/3 of the budget, flush the largest buffers down to 1/3 (after the previous flush has
  // been written, so buffered + in flight stays within the budget).
  if (buffered_ > settings_.buffer_budget / 3 * 2) flush_largest(settings_.buffer_budget / 3);
}

void SpillBins::flush_largest(uint64_t target) {
  drain();
  // Largest first, ties by key: the choice depends on the buffers alone.
  std::vector<std::pair<uint64_t, uint64_t>> sizes;  // (capacity bytes, key)
  if (!bins_.empty()) {
    for (auto& [k, b] : bins_)
      if (b.buffered) sizes.push_back({uint64_t(b.chunks) * chunk_bytes_, k});
  } else {
    for (auto& [k, b] : resident_bins_)
      if (b.size()) sizes.push_back({buffer_bytes(b), k});
  }
  std::sort(sizes.begin(), sizes.end(), std::greater<>());
  std::vector<FlushJob*> issued;
  FlushJob* job = nullptr;
  uint64_t job_raw = 0;
  for (auto& [bytes, k] : sizes) {
    if (buffered_ <= target) break;
    if (!job || job_raw >= kBatchBytes) {
      job = jobs_.emplace_back(std::make_unique<FlushJob>()).get();
      issued.push_back(job);
      job_raw = 0;
    }
    FlushJob::Entry& e = job->bins.emplace_back();
    e.key = k;
    if (!bins_.empty()) {
      Bin& b = bins_[k];
      e.head = b.head;
      e.tail = b.tail;
      e.n = b.buffered;
      e.chunks = b.chunks;
      b.head = b.tail = nullptr;
      b.buffered = b.chunks = 0;
    } else {
      auto it = resident_bins_.find(k);
      e.n = uint32_t(it->second.size());
      e.particles = std::make_unique<LatticeParticles>(std::move(it->second));
      resident_bins_.erase(it);
    }
    job_raw += uint64_t(e.n) * bytes_per_particle();
    buffered_ -= bytes;
    in_flight_ += bytes;
    stats_.flushes += 1;
  }
  note_high_water();
  for (FlushJob* j : issued) flush_tasks_.run([this, j] { run_job(*j); });
}

void SpillBins::drain() { flush_tasks_.wait(); }

void SpillBins::run_job(FlushJob& job) {
  std::unique_ptr<Compressor> c;
  {
    std::lock_guard<std::mutex> lock(pool_mutex_);
    if (!pool_.empty()) {
      c = std::move(pool_.back());
      pool_.pop_back();
    }
  }
  if (!c) c = std::make_unique<Compressor>();
  uint64_t counted = c->bytes();  // already in scratch_
  c->packed.size = 0;
  // One frame per bin: the list is kept (until finish()) at its exact size, not doubled.
  job.frames.reserve(job.bins.size());
  const uint32_t flags = flags_of(carried_);
  for (FlushJob::Entry& en : job.bins) {
    const uint64_t key = en.key;
    const size_t n = en.n;
    uint64_t bytes;
    c->shuffled.resize(n * bytes_per_particle());
    if (en.head) {
      shuffle_chain(en.head, n, c->shuffled.data());
      give_chain(en.head, en.tail);
      en.head = en.tail = nullptr;
      bytes = uint64_t(en.chunks) * chunk_bytes_;
    } else {
      shuffle(*en.particles, carried_, c->shuffled.data());
      bytes = buffer_bytes(*en.particles);
      en.particles.reset();
    }
    const size_t raw_size = c->shuffled.size;
    const size_t bound = ZSTD_compressBound(raw_size);
    const size_t at = c->packed.size;
    c->packed.resize(at + kHeaderBytes + bound);
    // Scratch growth is counted before the buffer's bytes leave the in-flight count.
    if (c->bytes() > counted) {
      scratch_ += c->bytes() - counted;
      counted = c->bytes();
    }
    const size_t comp = ZSTD_compressCCtx(c->cctx, c->packed.data() + at + kHeaderBytes, bound,
                                          c->shuffled.data(), raw_size,
                                          settings_.zstd_level);
    if (ZSTD_isError(comp))
      throw Error(Stage::output, std::string("zstd: ") + ZSTD_getErrorName(comp));
    uint8_t* h = c->packed.data() + at;
    put32(h, kMagic);
    put32(h + 4, uint32_t(n));
    put32(h + 8, flags);
    put32(h + 12, uint32_t(raw_size));
    put32(h + 16, uint32_t(comp));
    put64(h + 20, key);
    put64(h + 28, XXH64(c->shuffled.data(), raw_size, 0));
    c->packed.resize(at + kHeaderBytes + comp);
    job.frames.push_back({key, {uint64_t(at), uint32_t(kHeaderBytes + comp), uint32_t(n)}});
    job.raw_bytes += raw_size;
    in_flight_ -= bytes;
  }
  std::vector<FlushJob::Entry>().swap(job.bins);
  const size_t total = c->packed.size;
  int fd = -1;
  uint32_t segment = 0;
  uint64_t base = 0;
  {
    std::lock_guard<std::mutex> lock(segment_mutex_);
    if (!work_created_) {
      std::error_code ec;
      fs::create_directories(settings_.work_dir, ec);
      if (ec) throw Error(Stage::output, settings_.work_dir.string() +
                                             ": cannot create work directory: " + ec.message());
      work_created_ = true;
    }
    if (segment_fds_.empty() || segment_size_ >= settings_.segment_bytes) {
      fs::path p =
          settings_.work_dir / ("segment_" + std::to_string(segment_fds_.size()) + ".ssp");
      int nfd = ::open(p.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
      if (nfd < 0) io_fail(p, "cannot create spill segment", errno);
      segment_fds_.push_back(nfd);
      segment_size_ = 0;
    }
    fd = segment_fds_.back();
    segment = uint32_t(segment_fds_.size() - 1);
    base = segment_size_;
    segment_size_ += total;
  }
  size_t done = 0;
  while (done < total) {
    ssize_t w = ::pwrite(fd, c->packed.data() + done, total - done, off_t(base + done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      io_fail(settings_.work_dir / ("segment_" + std::to_string(segment) + ".ssp"),
              "spill write failed", w < 0 ? errno : EIO);
    done += size_t(w);
  }
  if (base + total >= (uint64_t(1) << Extent::kOffsetBits) ||
      segment >= (uint32_t(1) << (64 - Extent::kOffsetBits)))
    throw Error(Stage::output, "spill bins: segment too large or too many segments");
  for (FrameRef& f : job.frames)
    f.e.place = (f.e.place + base) | uint64_t(segment) << Extent::kOffsetBits;
  job.spilled_bytes = total;
  std::lock_guard<std::mutex> lock(pool_mutex_);
  pool_.push_back(std::move(c));
}

uint64_t SpillBins::finish(uint64_t resident_budget) {
  drain();
  if (buffered_ > resident_budget) {
    flush_largest(resident_budget);
    drain();
  }
  // The flush tasks are done: their scratch goes back now (the brick stage does not need it).
  {
    std::lock_guard<std::mutex> lock(pool_mutex_);
    pool_.clear();
  }
  scratch_ = 0;
  build_table();
  resident_ = buffered_;
  return resident_;
}

void SpillBins::build_table() {
  // Bins: from the binning map on the first call, from the table afterwards.
  if (!bins_.empty()) {
    keys_.clear();
    keys_.reserve(bins_.size());
    for (auto& [k, b] : bins_) keys_.push_back(k);
    std::sort(keys_.begin(), keys_.end());
    totals_.assign(keys_.size(), 0);
    // Chains still buffered become plain arrays (at most the buffer budget), then the slabs
    // go back whole.
    // The copies run in parallel (each bin its own arrays), then sum in key order.
    buffered_ = 0;
    std::vector<std::pair<const Bin*, LatticeParticles*>> copies;
    for (size_t i = 0; i < keys_.size(); ++i) {
      Bin& b = bins_.find(keys_[i])->second;
      if (b.total > UINT32_MAX) throw Error(Stage::output, "spill bins: a bin over 2^32 particles");
      totals_[i] = uint32_t(b.total);
      if (b.buffered) copies.push_back({&b, &resident_bins_[keys_[i]]});
    }
    tbb::parallel_for(tbb::blocked_range<size_t>(0, copies.size()),
                      [&](const tbb::blocked_range<size_t>& r) {
                        for (size_t j = r.begin(); j < r.end(); ++j)
                          chain_to_particles(copies[j].first->head, copies[j].first->buffered,
                                             *copies[j].second);
                      });
    for (const auto& c : copies) buffered_ += buffer_bytes(*c.second);
    stats_.buffer_high_water =  // the arrays and the slabs are both alive here
        std::max(stats_.buffer_high_water, slab_bytes_.load() + buffered_);
    std::unordered_map<uint64_t, Bin>().swap(bins_);
    std::lock_guard<std::mutex> lock(chunk_mutex_);
    std::vector<Chunk*>().swap(free_chunks_);
    std::vector<Chunk*>().swap(route_free_);
    slabs_.clear();
    slabs_.shrink_to_fit();
    slab_bytes_ = 0;
  }
  // Frames: every job's list in issue order, grouped by bin (stable: flush order kept).
  std::vector<FrameRef> all;
  size_t nframes = extents_.size();
  for (const auto& j : jobs_) nframes += j->frames.size();
  all.reserve(nframes);
  for (size_t i = 0; i < keys_.size(); ++i)  // frames of earlier finish() calls come first
    for (uint32_t e = first_extent_.empty() ? 0 : first_extent_[i];
         !first_extent_.empty() && e < first_extent_[i + 1]; ++e)
      all.push_back({keys_[i], extents_[e]});
  for (const auto& j : jobs_) {
    all.insert(all.end(), j->frames.begin(), j->frames.end());
    stats_.frames += j->frames.size();
    stats_.raw_bytes += j->raw_bytes;
    stats_.spilled_bytes += j->spilled_bytes;
  }
  jobs_.clear();
  jobs_.shrink_to_fit();
  std::stable_sort(all.begin(), all.end(),
                   [](const FrameRef& a, const FrameRef& b) { return a.key < b.key; });
  if (all.size() >= UINT32_MAX) throw Error(Stage::output, "spill bins: too many spill frames");
  extents_.clear();
  extents_.shrink_to_fit();
  extents_.reserve(all.size());
  first_extent_.assign(keys_.size() + 1, 0);
  size_t f = 0;
  for (size_t i = 0; i < keys_.size(); ++i) {
    first_extent_[i] = uint32_t(extents_.size());
    while (f < all.size() && all[f].key == keys_[i]) extents_.push_back(all[f++].e);
  }
  first_extent_[keys_.size()] = uint32_t(extents_.size());
  std::vector<FrameRef>().swap(all);

  bricks_ = bricks_within_reach(keys_, totals_, plan_.brick_reach(), &stats_.max_gather);
  bricks_.shrink_to_fit();
  stats_.max_bin = 0;
  for (uint32_t t : totals_) stats_.max_bin = std::max<size_t>(stats_.max_bin, t);
  stats_.bins = keys_.size();
  stats_.table_bytes = keys_.capacity() * 8 + totals_.capacity() * 4 +
                       first_extent_.capacity() * 4 + extents_.capacity() * sizeof(Extent) +
                       bricks_.capacity() * sizeof(Index3) +
                       resident_bins_.size() * (sizeof(LatticeParticles) + 32);
}

std::vector<Index3> bricks_within_reach(const std::vector<uint64_t>& keys,
                                       const std::vector<uint32_t>& totals, int64_t reach,
                                       size_t* max_gather) {
  // Every brick within reach of a non-empty bin, ascending by key, and the largest possible
  // gather. pack_index3 is a biased bit packing, so shifting every brick by the same offset d
  // shifts its key by the constant delta(d) and keeps the order: the bricks are the merge of
  // the (2·reach + 1)^3 shifted copies of the sorted bin keys, taken without building them.
  // Each copy's element is one bin within reach of that brick.
  std::vector<int64_t> delta;
  for (int64_t dz = -reach; dz <= reach; ++dz)
    for (int64_t dy = -reach; dy <= reach; ++dy)
      for (int64_t dx = -reach; dx <= reach; ++dx)
        delta.push_back(int64_t(uint64_t(dz) << 42) + int64_t(uint64_t(dy) << 21) + dx);
  using Head = std::pair<uint64_t, uint32_t>;  // (shifted key, copy), min-heap
  std::vector<Head> heap;
  std::vector<uint32_t> pos(delta.size(), 0);
  auto push = [&](uint32_t c) {
    if (pos[c] < keys.size()) {
      heap.push_back({uint64_t(int64_t(keys[pos[c]]) + delta[c]), c});
      std::push_heap(heap.begin(), heap.end(), std::greater<>());
    }
  };
  for (uint32_t c = 0; c < delta.size(); ++c) push(c);
  std::vector<Index3> bricks;
  size_t most = 0;
  while (!heap.empty()) {
    const uint64_t k = heap.front().first;
    uint64_t g = 0;
    while (!heap.empty() && heap.front().first == k) {
      const uint32_t c = heap.front().second;
      std::pop_heap(heap.begin(), heap.end(), std::greater<>());
      heap.pop_back();
      g += totals[pos[c]];
      ++pos[c];
      push(c);
    }
    bricks.push_back(unpack_index3(k));
    most = std::max<size_t>(most, g);
  }
  if (max_gather) *max_gather = most;
  return bricks;
}

std::shared_ptr<const SpillBins::DecodedBin> SpillBins::load_extents(uint64_t key,
                                                                     size_t bin) const {
  {
    std::lock_guard<std::mutex> lock(cache_mutex_);
    auto it = cache_.find(key);
    if (it != cache_.end()) {
      lru_.splice(lru_.begin(), lru_, it->second.second);
      return it->second.first;
    }
  }
  size_t n = 0;
  for (uint32_t ei = first_extent_[bin]; ei < first_extent_[bin + 1]; ++ei) n += extents_[ei].count;
  const size_t stride = (n * sizeof(float) + 7) / 8 * 8;  // one float array, 8-byte aligned
  const size_t nf = size_t(nfloat_);
  const size_t want = std::max<size_t>(1, nf * stride + (carried_.id ? n * sizeof(int64_t) : 0));
  static const size_t page = size_t(::sysconf(_SC_PAGESIZE));
  auto out = std::make_shared<DecodedBin>();
  out->pool = mappings_;
  const auto [block, mapped] = mappings_->get((want + page - 1) / page * page);
  out->block = block;
  out->bytes = mapped;
  uint8_t* base = static_cast<uint8_t*>(block);
  float* floats[7] = {};
  for (size_t a = 0; a < nf; ++a) floats[a] = reinterpret_cast<float*>(base + a * stride);
  int64_t* ids = carried_.id ? reinterpret_cast<int64_t*>(base + nf * stride) : nullptr;
  ParticleSpan& sp = out->span;
  sp.x = floats[0];
  sp.y = floats[1];
  sp.z = floats[2];
  if (carried_.velocity) {
    sp.vx = floats[3];
    sp.vy = floats[4];
    sp.vz = floats[5];
  }
  if (carried_.density) sp.density = floats[nf - 1];
  sp.id = ids;
  sp.size = n;
  // Per-thread read scratch, reused across loads.
  thread_local std::vector<uint8_t> comp, raw;
  size_t done_particles = 0;
  for (uint32_t ei = first_extent_[bin]; ei < first_extent_[bin + 1]; ++ei) {
    const Extent& e = extents_[ei];
    const fs::path seg = settings_.work_dir / ("segment_" + std::to_string(e.segment()) + ".ssp");
    comp.resize(e.size);
    size_t done = 0;
    while (done < e.size) {
      ssize_t r = ::pread(segment_fds_[e.segment()], comp.data() + done, e.size - done,
                          off_t(e.offset() + done));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) throw Error(Stage::input, seg.string() + ": spill read failed at byte " +
                                                std::to_string(e.offset()));
      done += size_t(r);
    }
    const uint8_t* h = comp.data();
    auto corrupt = [&](const char* what) {
      return Error(Stage::input, seg.string() + ": corrupt spill frame at byte " +
                                     std::to_string(e.offset()) + " (" + what + ")");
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
    float* at[7];
    for (size_t a = 0; a < nf; ++a) at[a] = floats[a] + done_particles;
    unshuffle_to(raw.data(), count, std::span<float* const>(at, nf),
                 ids ? ids + done_particles : nullptr);
    done_particles += count;
  }
  const uint64_t bytes = out->bytes;  // what is mapped
  std::lock_guard<std::mutex> lock(cache_mutex_);
  ++decoded_;
  auto it = cache_.find(key);
  if (it != cache_.end()) return it->second.first;
  lru_.push_front(key);
  cache_[key] = {out, lru_.begin()};
  cache_bytes_ += bytes;
  // The pool's idle mappings count against the same budget.
  while (cache_bytes_ + mappings_->cap() > settings_.cache_budget && lru_.size() > 1) {
    uint64_t victim = lru_.back();
    lru_.pop_back();
    auto v = cache_.find(victim);
    cache_bytes_ -= v->second.first->bytes;  // as charged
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
  const uint64_t key = keys_[i];
  auto rit = resident_bins_.find(key);
  static const LatticeParticles kNone;
  const LatticeParticles& b = rit == resident_bins_.end() ? kNone : rit->second;
  ParticleSpan s;
  if (first_extent_[i] == first_extent_[i + 1]) {
    s = span_of(b);
  } else {
    auto spilled = load_extents(key, i);
    if (b.size() == 0) {
      s = spilled->span;
      hold.push_back(std::move(spilled));
    } else {
      auto m = std::make_shared<LatticeParticles>();
      const ParticleSpan& d = spilled->span;
      auto copy = [&](std::vector<float>& v, const float* a) {
        if (a) v.assign(a, a + d.size);
      };
      copy(m->x, d.x);
      copy(m->y, d.y);
      copy(m->z, d.z);
      copy(m->vx, d.vx);
      copy(m->vy, d.vy);
      copy(m->vz, d.vz);
      copy(m->density, d.density);
      if (d.id) m->id.assign(d.id, d.id + d.size);
      m->x.insert(m->x.end(), b.x.begin(), b.x.end());
      m->y.insert(m->y.end(), b.y.begin(), b.y.end());
      m->z.insert(m->z.end(), b.z.begin(), b.z.end());
      m->id.insert(m->id.end(), b.id.begin(), b.id.end());
      m->vx.insert(m->vx.end(), b.vx.begin(), b.vx.end());
      m->vy.insert(m->vy.end(), b.vy.begin(), b.vy.end());
      m->vz.insert(m->vz.end(), b.vz.begin(), b.vz.end());
      m->density.insert(m->density.end(), b.density.begin(), b.density.end());
      s = span_of(*m);
      hold.push_back(std::move(m));
    }
  }
  attach_quantities(i, s, hold);
  return s;
}

void SpillBins::release_particles() {
  release_quantities();
  std::unordered_map<uint64_t, LatticeParticles>().swap(resident_bins_);
  std::lock_guard<std::mutex> lock(cache_mutex_);
  cache_.clear();
  lru_.clear();
  cache_bytes_ = 0;
}

}  // namespace surfstream
