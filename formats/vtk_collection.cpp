#include "formats/vtk_collection.h"

#include <expat.h>

#include <charconv>
#include <cstring>
#include <filesystem>

#include "formats/byte_stream.h"
#include "formats/region_stream.h"
#include "formats/vtk_xml_reader.h"

namespace surfstream {
namespace {

namespace fs = std::filesystem;

// One expat pass over a small XML index file; calls `on_element(depth, name, atts)` for each start tag.
// Index files are small: more than 64 MiB is refused.
template <class F>
void parse_index(const std::string& path, const std::string& prefix, F on_element) {
  struct State {
    F* f;
    int depth = 0;
    std::string err;
    XML_Parser p;
  } st{&on_element, 0, {}, XML_ParserCreate(nullptr)};
  if (!st.p) detail::fail(prefix, "cannot create XML parser");
  struct Free { XML_Parser p; ~Free() { XML_ParserFree(p); } } guard{st.p};
  XML_SetUserData(st.p, &st);
  XML_SetElementHandler(
      st.p,
      [](void* ud, const XML_Char* name, const XML_Char** atts) {
        auto* s = static_cast<State*>(ud);
        ++s->depth;
        if (!s->err.empty()) return;
        s->err = (*s->f)(s->depth, std::string_view(name), atts);
        if (!s->err.empty()) {
          s->err += " at line " + std::to_string(XML_GetCurrentLineNumber(s->p));
          XML_StopParser(s->p, XML_FALSE);
        }
      },
      [](void* ud, const XML_Char*) { --static_cast<State*>(ud)->depth; });
  detail::FileByteStream in(path, prefix, size_t(64) << 10);
  uint64_t total = 0;
  for (;;) {
    size_t n = 0;
    if (in.ensure(1)) n = std::min<size_t>(in.available(), size_t(64) << 10);
    total += n;
    if (total > (uint64_t(64) << 20)) detail::fail(prefix, "index file larger than 64 MiB");
    bool last = n == 0;
    XML_Status rc = XML_Parse(st.p, reinterpret_cast<const char*>(in.data()), int(n), last);
    in.advance(n);
    if (!st.err.empty()) detail::fail(prefix, st.err);
    if (rc != XML_STATUS_OK)
      detail::fail(prefix, std::string("XML error: ") + XML_ErrorString(XML_GetErrorCode(st.p)) + " at line " +
                               std::to_string(XML_GetCurrentLineNumber(st.p)) + " (byte " +
                               std::to_string(XML_GetCurrentByteIndex(st.p)) + ")");
    if (last) break;
  }
}

const char* attr(const XML_Char** atts, const char* key) {
  for (size_t i = 0; atts[i]; i += 2)
    if (std::strcmp(atts[i], key) == 0) return atts[i + 1];
  return nullptr;
}

std::string resolve(const std::string& index_path, const std::string& file) {
  fs::path f(file);
  if (f.is_absolute()) return file;
  return (fs::path(index_path).parent_path() / f).lexically_normal().string();
}

// .pvtu / .pvtp: the pieces in turn.
class ParallelReader final : public ParticleReader {
 public:
  explicit ParallelReader(const std::string& path) : path_(path) {
    std::string prefix = path + ": pvtu";
    std::string type;
    parse_index(path, prefix, [&](int depth, std::string_view el, const XML_Char** atts) -> std::string {
      if (depth == 1) {
        if (el != "VTKFile") return "root element is <" + detail::shorten(el) + ">, expected <VTKFile>";
        const char* t = attr(atts, "type");
        type = t ? t : "";
        if (type != "PUnstructuredGrid" && type != "PPolyData")
          return "unsupported VTKFile type '" + detail::shorten(type) + "' (supported: PUnstructuredGrid, PPolyData)";
        return "";
      }
      if (depth == 3 && el == "Piece") {
        const char* s = attr(atts, "Source");
        if (!s || !*s) return "Piece without a Source";
        pieces_.push_back(resolve(path, s));
      }
      return "";
    });
    info_.format = type == "PPolyData" ? "pvtp" : "pvtu";
    prefix = path + ": " + info_.format;
    if (type.empty()) detail::fail(prefix, "no <VTKFile> element");
    if (pieces_.empty()) detail::fail(prefix, "no <Piece Source=...> in <" + type + ">");
    // Counts and attributes: each piece scanned once (its metadata only), then closed.
    info_.attributes = {true, true, true};
    int64_t total = 0;
    for (const std::string& p : pieces_) {
      auto r = open_piece(p);
      const ParticleFileInfo& i = r->info();
      total = i.declared_count < 0 || total < 0 ? -1 : total + i.declared_count;
      if (i.declared_count != 0)
        info_.attributes = {info_.attributes.id && i.attributes.id, info_.attributes.velocity && i.attributes.velocity,
                            info_.attributes.density && i.attributes.density};
    }
    info_.declared_count = total;
  }

  const ParticleFileInfo& info() const override { return info_; }

  size_t read(ParticleBlock& b, size_t max_count) override {
    b.clear();
    while (next_ <= pieces_.size()) {
      if (!cur_) {
        if (next_ == pieces_.size()) return 0;
        cur_ = open_piece(pieces_[next_++]);
      }
      size_t n = cur_->read(b, max_count);
      if (n > 0) {
        const AttributeSet& a = info_.attributes;
        if (!a.id) b.id.clear();
        if (!a.velocity) { b.vx.clear(); b.vy.clear(); b.vz.clear(); }
        if (!a.density) b.density.clear();
        return n;
      }
      cur_.reset();
    }
    return 0;
  }

 private:
  std::unique_ptr<ParticleReader> open_piece(const std::string& p) {
    std::error_code ec;
    if (!fs::is_regular_file(p, ec))
      detail::fail(path_ + ": " + info_.format, "piece file " + p + " does not exist");
    return open_vtk_xml_reader(p);
  }

  std::string path_;
  std::vector<std::string> pieces_;
  size_t next_ = 0;
  std::unique_ptr<ParticleReader> cur_;
  ParticleFileInfo info_;
};

}  // namespace

std::vector<PvdEntry> read_pvd(const std::string& path) {
  const std::string prefix = path + ": pvd";
  std::vector<PvdEntry> out;
  bool collection = false;
  parse_index(path, prefix, [&](int depth, std::string_view el, const XML_Char** atts) -> std::string {
    if (depth == 1) {
      if (el != "VTKFile") return "root element is <" + detail::shorten(el) + ">, expected <VTKFile>";
      const char* t = attr(atts, "type");
      if (!t || std::strcmp(t, "Collection") != 0)
        return "VTKFile type '" + detail::shorten(t ? t : "") + "' is not a Collection";
      collection = true;
      return "";
    }
    if (depth == 3 && el == "DataSet") {
      const char* f = attr(atts, "file");
      if (!f || !*f) return "DataSet without a file";
      PvdEntry e;
      const char* t = attr(atts, "timestep");
      std::string ts = t ? t : "0";
      auto r = std::from_chars(ts.data(), ts.data() + ts.size(), e.time);
      if (r.ec != std::errc() || r.ptr != ts.data() + ts.size())
        return "DataSet timestep '" + detail::shorten(ts) + "' is not a number";
      e.file = resolve(path, f);
      if (!out.empty() && out.back().time == e.time)
        return "two DataSets for timestep " + ts + " (multi-part frames are not supported)";
      out.push_back(std::move(e));
    }
    return "";
  });
  if (!collection) detail::fail(prefix, "no <VTKFile type=\"Collection\"> element");
  if (out.empty()) detail::fail(prefix, "no <DataSet> in the <Collection>");
  return out;
}

std::unique_ptr<ParticleReader> open_vtk_parallel_reader(const std::string& path) {
  return std::make_unique<ParallelReader>(path);
}

}  // namespace surfstream
