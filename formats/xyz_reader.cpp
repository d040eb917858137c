#include "formats/xyz_reader.h"

#include <bit>
#include <filesystem>
#include <system_error>

#include "formats/byte_stream.h"

namespace surfstream {
namespace {

using detail::ScalarType;

class XyzReader final : public ParticleReader {
 public:
  XyzReader(const std::string& path, bool as_double)
      : prefix_(path + (as_double ? ": xyz64" : ": xyz")),
        stream_(path, prefix_),
        type_(as_double ? ScalarType::f64 : ScalarType::f32),
        stride_(as_double ? 24 : 12) {
    std::error_code ec;
    uint64_t size = std::filesystem::file_size(path, ec);
    if (ec) detail::fail(prefix_, "cannot get file size: " + ec.message());
    if (size % stride_ != 0)
      detail::fail(prefix_, "file size " + std::to_string(size) + " bytes is not a multiple of " +
                                std::to_string(stride_) + " (" + (as_double ? "3 x float64" : "3 x float32") +
                                " per particle)");
    total_ = size / stride_;
    info_.format = as_double ? "xyz64" : "xyz";
    info_.declared_count = int64_t(total_);
  }

  const ParticleFileInfo& info() const override { return info_; }

  bool select_range(uint64_t first, uint64_t count) override {
    if (done_ != 0 || first > total_ || count > total_ - first ||
        !stream_.seek_forward(first * stride_))
      return false;
    done_ = first;
    total_ = first + count;
    return true;
  }

  size_t read(ParticleBlock& block, size_t max_count) override {
    block.clear();
    uint64_t left = total_ - done_;
    size_t goal = size_t(left < max_count ? left : max_count);
    if (goal == 0) return 0;
    block.x.resize(goal); block.y.resize(goal); block.z.resize(goal);
    const bool swap = std::endian::native != std::endian::little;
    const size_t vs = stride_ / 3;
    size_t n = 0;
    while (n < goal) {
      if (!stream_.ensure(stride_))
        detail::fail(prefix_, "truncated data at byte " + std::to_string(stream_.offset()) + " (expected " +
                                  std::to_string(total_) + " particles, got " + std::to_string(done_ + n) + ")");
      size_t k = stream_.available() / stride_;
      if (k > goal - n) k = goal - n;
      if (k > (size_t(64) << 10) / stride_) k = (size_t(64) << 10) / stride_;  // cache-sized pieces
      const uint8_t* p = stream_.data();
      detail::decode_column(type_, swap, p, stride_, k, block.x.data() + n);
      detail::decode_column(type_, swap, p + vs, stride_, k, block.y.data() + n);
      detail::decode_column(type_, swap, p + 2 * vs, stride_, k, block.z.data() + n);
      stream_.advance(k * stride_);
      n += k;
    }
    done_ += goal;
    return goal;
  }

 private:
  std::string prefix_;
  detail::FileByteStream stream_;
  ScalarType type_;
  size_t stride_;
  uint64_t total_ = 0, done_ = 0;
  ParticleFileInfo info_;
};

}  // namespace

std::unique_ptr<ParticleReader> open_xyz_reader(const std::string& path, bool as_double) {
  return std::make_unique<XyzReader>(path, as_double);
}

}  // namespace surfstream
