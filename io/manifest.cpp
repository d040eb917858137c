#include "io/manifest.h"

#include <xxhash.h>

#include <algorithm>
#include <cmath>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <map>
#include <numeric>
#include <sstream>
#include <tuple>

#include "engine/error.h"
#include "io/atomic_file.h"

namespace surfstream {

using nlohmann::json;

namespace {

[[noreturn]] void bad(const std::string& where, const std::string& what) {
  throw Error(Stage::input, "manifest: " + where + ": " + what);
}

const json& field(const json& obj, const char* key, const std::string& where) {
  if (!obj.is_object()) bad(where, "expected an object");
  auto it = obj.find(key);
  if (it == obj.end()) bad(where.empty() ? std::string(key) : where + "." + key, "missing");
  return *it;
}

std::string sub(const std::string& where, const char* key) {
  return where.empty() ? std::string(key) : where + "." + key;
}

double get_number(const json& obj, const char* key, const std::string& where) {
  const json& v = field(obj, key, where);
  if (!v.is_number()) bad(sub(where, key), "expected a number");
  return v.get<double>();
}

int64_t get_int(const json& v, const std::string& where) {
  if (!v.is_number_integer()) bad(where, "expected an integer");
  if (v.is_number_unsigned() && v.get<uint64_t>() > uint64_t(INT64_MAX)) bad(where, "too large");
  return v.get<int64_t>();
}

uint64_t get_count(const json& obj, const char* key, const std::string& where) {
  const json& v = field(obj, key, where);
  if (!v.is_number_integer() || (v.is_number_integer() && !v.is_number_unsigned() &&
                                 v.get<int64_t>() < 0))
    bad(sub(where, key), "expected a non-negative integer");
  return v.get<uint64_t>();
}

std::string get_string(const json& obj, const char* key, const std::string& where) {
  const json& v = field(obj, key, where);
  if (!v.is_string()) bad(sub(where, key), "expected a string");
  return v.get<std::string>();
}

std::optional<std::string> get_opt_string(const json& obj, const char* key,
                                          const std::string& where) {
  const json& v = field(obj, key, where);
  if (v.is_null()) return std::nullopt;
  if (!v.is_string()) bad(sub(where, key), "expected a string or null");
  return v.get<std::string>();
}

std::array<double, 3> get_vec3(const json& v, const std::string& where) {
  if (!v.is_array() || v.size() != 3) bad(where, "expected an array of 3 numbers");
  std::array<double, 3> out{};
  for (int a = 0; a < 3; ++a) {
    if (!v[a].is_number()) bad(where, "expected an array of 3 numbers");
    out[a] = v[a].get<double>();
  }
  return out;
}

Index3 get_index3(const json& v, const std::string& where) {
  if (!v.is_array() || v.size() != 3) bad(where, "expected an array of 3 integers");
  Index3 out{};
  for (int a = 0; a < 3; ++a) out[a] = get_int(v[a], where);
  return out;
}

uint64_t parse_hex16(const std::string& s, const std::string& where) {
  if (s.size() != 16) bad(where, "expected 16 hex digits");
  uint64_t v = 0;
  for (char c : s) {
    int d;
    if (c >= '0' && c <= '9') d = c - '0';
    else if (c >= 'a' && c <= 'f') d = c - 'a' + 10;
    else if (c >= 'A' && c <= 'F') d = c - 'A' + 10;
    else bad(where, "expected 16 hex digits");
    v = (v << 4) | uint64_t(d);
  }
  return v;
}

float exact_float(double d, const std::string& where) {
  const float f = float(d);
  if (double(f) != d) bad(where, "not a float32 value");
  return f;
}

json quant_to_json(const Quantization& q) {
  return json{{"origin", {double(q.origin[0]), double(q.origin[1]), double(q.origin[2])}},
              {"range", double(q.range)},
              {"bits", q.bits},
              {"step", double(q.step)}};
}

Quantization quant_from_json(const json& j, const std::string& where) {
  Quantization q;
  const auto o = get_vec3(field(j, "origin", where), sub(where, "origin"));
  for (int a = 0; a < 3; ++a) q.origin[a] = exact_float(o[a], sub(where, "origin"));
  q.range = exact_float(get_number(j, "range", where), sub(where, "range"));
  q.bits = int(get_int(field(j, "bits", where), sub(where, "bits")));
  q.step = exact_float(get_number(j, "step", where), sub(where, "step"));
  if (q.bits < 1 || q.bits > 30) bad(sub(where, "bits"), "must be 1..30");
  if (!(q.step > 0.f) || !(q.range > 0.f)) bad(where, "step and range must be > 0");
  return q;
}

json attribute_to_json(const AttributeQuantization& a) {
  json origin = json::array();
  for (int c = 0; c < a.components; ++c) origin.push_back(double(a.origin[c]));
  return json{{"name", a.name},
              {"components", a.components},
              {"origin", origin},
              {"range", double(a.range)},
              {"bits", a.bits},
              {"step", double(a.step())}};
}

AttributeQuantization attribute_from_json(const json& j, const std::string& where) {
  AttributeQuantization a;
  a.name = get_string(j, "name", where);
  if (a.name.empty()) bad(sub(where, "name"), "must not be empty");
  const int64_t comps = get_int(field(j, "components", where), sub(where, "components"));
  if (comps < 1 || comps > 3) bad(sub(where, "components"), "must be 1..3");
  a.components = int(comps);
  const json& o = field(j, "origin", where);
  if (!o.is_array() || o.size() != size_t(comps))
    bad(sub(where, "origin"), "expected one number per component");
  for (int c = 0; c < a.components; ++c) {
    if (!o[c].is_number()) bad(sub(where, "origin"), "expected numbers");
    a.origin[c] = exact_float(o[c].get<double>(), sub(where, "origin"));
  }
  a.range = exact_float(get_number(j, "range", where), sub(where, "range"));
  if (!(a.range > 0.f) || !std::isfinite(a.range)) bad(sub(where, "range"), "must be > 0");
  a.bits = int(get_int(field(j, "bits", where), sub(where, "bits")));
  if (a.bits < 1 || a.bits > 30) bad(sub(where, "bits"), "must be 1..30");
  return a;
}

bool safe_relative(const std::string& file) {
  if (file.empty() || file.front() == '/' || file.find('\\') != std::string::npos) return false;
  std::filesystem::path p(file);
  for (const auto& part : p)
    if (part == ".." || part == ".") return false;
  return true;
}

json index3_json(const Index3& b) { return json::array({b[0], b[1], b[2]}); }

BBox get_bbox(const json& jc, const std::string& wc) {
  const json& bb = field(jc, "bbox", wc);
  if (!bb.is_array() || bb.size() != 2) bad(wc + ".bbox", "expected [[x0,y0,z0],[x1,y1,z1]]");
  return {get_vec3(bb[0], wc + ".bbox"), get_vec3(bb[1], wc + ".bbox")};
}

json bbox_json(const BBox& b) {
  return {{b[0][0], b[0][1], b[0][2]}, {b[1][0], b[1][1], b[1][2]}};
}

/// A chunk's "lod" array: levels 1..N in order.
std::vector<LodRecord> read_lod_records(const json& arr, const std::string& where) {
  if (!arr.is_array()) bad(where, "expected an array");
  std::vector<LodRecord> out;
  for (size_t k = 0; k < arr.size(); ++k) {
    const json& jl = arr[k];
    const std::string wl = where + "[" + std::to_string(k) + "]";
    LodRecord l;
    l.level = int(get_int(field(jl, "level", wl), wl + ".level"));
    if (l.level != int(k) + 1) bad(wl + ".level", "expected " + std::to_string(k + 1));
    l.file = get_string(jl, "file", wl);
    if (!safe_relative(l.file)) bad(wl + ".file", "must be a relative path inside the cache");
    l.vertices = get_count(jl, "vertices", wl);
    l.triangles = get_count(jl, "triangles", wl);
    l.bytes = get_count(jl, "bytes", wl);
    l.bbox = get_bbox(jl, wl);
    l.xxh64 = parse_hex16(get_string(jl, "xxh64", wl), wl + ".xxh64");
    l.error_dx = get_number(jl, "error_dx", wl);
    if (!(l.error_dx >= 0) || !std::isfinite(l.error_dx))
      bad(wl + ".error_dx", "must be a finite number >= 0");
    out.push_back(std::move(l));
  }
  return out;
}

/// A "chunks" (mesh) or "points" (spray) array of records, sorted by brick, unique bricks.
void read_records(const json& arr, const std::string& where, bool points,
                  std::vector<ChunkRecord>& out) {
  if (!arr.is_array()) bad(where, "expected an array");
  for (size_t k = 0; k < arr.size(); ++k) {
    const json& jc = arr[k];
    const std::string wc = where + "[" + std::to_string(k) + "]";
    ChunkRecord c;
    c.brick = get_index3(field(jc, "brick", wc), wc + ".brick");
    c.file = get_string(jc, "file", wc);
    if (!safe_relative(c.file)) bad(wc + ".file", "must be a relative path inside the cache");
    c.vertices = get_count(jc, points ? "points" : "vertices", wc);
    if (!points) c.triangles = get_count(jc, "triangles", wc);
    c.bytes = get_count(jc, "bytes", wc);
    c.bbox = get_bbox(jc, wc);
    c.xxh64 = parse_hex16(get_string(jc, "xxh64", wc), wc + ".xxh64");
    if (auto it = jc.find("lod"); !points && it != jc.end() && !it->is_null())
      c.lod = read_lod_records(*it, wc + ".lod");
    out.push_back(std::move(c));
  }
  std::sort(out.begin(), out.end(),
            [](const ChunkRecord& a, const ChunkRecord& b) { return a.brick < b.brick; });
  for (size_t k = 1; k < out.size(); ++k)
    if (out[k].brick == out[k - 1].brick) bad(where, "duplicate brick");
}

json lod_records_json(const std::vector<LodRecord>& lod) {
  json jl = json::array();
  for (const LodRecord& l : lod)
    jl.push_back({{"level", l.level}, {"file", l.file}, {"vertices", l.vertices},
                  {"triangles", l.triangles}, {"bytes", l.bytes}, {"bbox", bbox_json(l.bbox)},
                  {"xxh64", hex16(l.xxh64)}, {"error_dx", l.error_dx}});
  return jl;
}

json record_json(const ChunkRecord& c, bool points) {
  json j = {{"brick", index3_json(c.brick)}, {"file", c.file}};
  if (points) {
    j["points"] = c.vertices;
  } else {
    j["vertices"] = c.vertices;
    j["triangles"] = c.triangles;
  }
  j["bytes"] = c.bytes;
  j["bbox"] = bbox_json(c.bbox);
  j["xxh64"] = hex16(c.xxh64);
  if (!c.lod.empty()) j["lod"] = lod_records_json(c.lod);
  return j;
}

/// A frame's "lod_regions" array, sorted by region, unique regions, one region size.
void read_region_records(const json& arr, const std::string& where,
                         std::vector<RegionRecord>& out) {
  if (!arr.is_array()) bad(where, "expected an array");
  for (size_t k = 0; k < arr.size(); ++k) {
    const json& jr = arr[k];
    const std::string wr = where + "[" + std::to_string(k) + "]";
    RegionRecord r;
    r.region = get_index3(field(jr, "region", wr), wr + ".region");
    const int64_t n = get_int(field(jr, "bricks", wr), wr + ".bricks");
    if (n < 1 || n > 64) bad(wr + ".bricks", "must be 1..64");
    r.bricks = int(n);
    if (!out.empty() && out.front().bricks != r.bricks) bad(wr + ".bricks", "differs from the frame's other regions");
    r.lod = read_lod_records(field(jr, "lod", wr), wr + ".lod");
    out.push_back(std::move(r));
  }
  std::sort(out.begin(), out.end(),
            [](const RegionRecord& a, const RegionRecord& b) { return a.region < b.region; });
  for (size_t k = 1; k < out.size(); ++k)
    if (out[k].region == out[k - 1].region) bad(where, "duplicate region");
}

}  // namespace

std::string hex16(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

std::string parameters_hash(const json& parameters) {
  const std::string s = parameters.dump();
  return hex16(XXH64(s.data(), s.size(), 0));
}

ChunkRecord lod_chunk(const ChunkRecord& c, int level) {
  ChunkRecord r = c;
  r.lod.clear();
  if (level == 0) return r;
  if (level < 0 || size_t(level) > c.lod.size())
    throw Error(Stage::input, c.file + ": has no level of detail " + std::to_string(level) +
                                  " (levels: 0.." + std::to_string(c.lod.size()) + ")");
  const LodRecord& l = c.lod[size_t(level) - 1];
  r.file = l.file;
  std::tie(r.vertices, r.triangles, r.bytes, r.bbox, r.xxh64) =
      std::tie(l.vertices, l.triangles, l.bytes, l.bbox, l.xxh64);
  return r;
}

int frame_lod_levels(const FrameRecord& f) {
  if (f.chunks.empty()) return 0;
  size_t n = SIZE_MAX;
  if (!f.regions.empty()) {
    for (const RegionRecord& r : f.regions) n = std::min(n, r.lod.size());
    return int(n);
  }
  for (const ChunkRecord& c : f.chunks) n = std::min(n, c.lod.size());
  return int(n);
}

Index3 region_of(const Index3& b, int bricks) {
  Index3 r;
  for (int a = 0; a < 3; ++a)
    r[a] = floor_div(b[a], bricks);
  return r;
}

std::vector<ChunkRecord> region_view(const FrameRecord& f, const std::vector<int>& levels,
                                     std::vector<int>* extent) {
  std::map<Index3, size_t> slot;  // region -> index in f.regions
  for (size_t i = 0; i < f.regions.size(); ++i) slot.emplace(f.regions[i].region, i);
  std::vector<ChunkRecord> out;
  std::vector<bool> emitted(f.regions.size(), false);
  if (extent) extent->clear();
  for (const ChunkRecord& c : f.chunks) {
    auto it = f.regions.empty() ? slot.end() : slot.find(region_of(c.brick, f.regions[0].bricks));
    const int level = it == slot.end() ? 0 : levels.at(it->second);
    if (level == 0) {
      out.push_back(c);
      out.back().lod.clear();
      if (extent) extent->push_back(1);
      continue;
    }
    if (emitted[it->second]) continue;
    emitted[it->second] = true;
    const RegionRecord& r = f.regions[it->second];
    if (level < 0 || size_t(level) > r.lod.size())
      throw Error(Stage::input, "region " + std::to_string(r.region[0]) + "," +
                                    std::to_string(r.region[1]) + "," + std::to_string(r.region[2]) +
                                    " of frame " + std::to_string(f.index) +
                                    " has no level of detail " + std::to_string(level));
    const LodRecord& l = r.lod[size_t(level) - 1];
    ChunkRecord m;
    m.brick = r.region;
    m.file = l.file;
    std::tie(m.vertices, m.triangles, m.bytes, m.bbox, m.xxh64) =
        std::tie(l.vertices, l.triangles, l.bytes, l.bbox, l.xxh64);
    out.push_back(std::move(m));
    if (extent) extent->push_back(r.bricks);
  }
  return out;
}

const FrameRecord* Manifest::find_frame(int64_t index) const {
  auto it = std::lower_bound(frames.begin(), frames.end(), index,
                             [](const FrameRecord& f, int64_t i) { return f.index < i; });
  return (it != frames.end() && it->index == index) ? &*it : nullptr;
}

std::optional<Quantization> Manifest::shared_quantization() const {
  std::optional<Quantization> shared;
  for (const FrameRecord& f : frames) {
    if (!f.quantization) continue;
    if (!shared) shared = f.quantization;
    else if (!same(*shared, *f.quantization)) return std::nullopt;
  }
  return shared;
}

void to_json(json& j, const Manifest& m) {
  const ManifestHeader& h = m.header;
  if (!h.parameters.is_object())
    throw Error(Stage::output, "manifest: parameters must be a JSON object");
  j = json::object();
  j["format"] = kManifestFormat;
  bool points = false;
  for (const FrameRecord& f : m.frames) points = points || !f.points.empty();
  j["version"] = points ? kManifestVersionPoints : kManifestVersion;
  j["units"] = h.units ? json(*h.units) : json(nullptr);
  j["up_axis"] = h.up_axis ? json(*h.up_axis) : json(nullptr);
  j["fps"] = h.fps ? json(*h.fps) : json(nullptr);
  j["lattice"] = {{"anchor", {h.lattice.anchor[0], h.lattice.anchor[1], h.lattice.anchor[2]}},
                  {"cell_size", h.lattice.dx}};
  j["brick_cells"] = h.brick_cells;
  j["method"] = h.method;
  j["parameters"] = h.parameters;
  j["parameters_hash"] = parameters_hash(h.parameters);
  const std::optional<Quantization> shared = m.shared_quantization();
  if (shared) j["quantization"] = quant_to_json(*shared);

  std::vector<size_t> order(m.frames.size());
  std::iota(order.begin(), order.end(), size_t(0));
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return m.frames[a].index < m.frames[b].index; });
  json frames = json::array();
  for (size_t fi : order) {
    const FrameRecord& f = m.frames[fi];
    json jf = json::object();
    jf["index"] = f.index;
    jf["source"] = f.source;
    jf["complete"] = f.complete;
    if (f.time) jf["time"] = *f.time;
    jf["particles"] = f.particles;
    jf["dropped_outside_clip"] = f.dropped_outside_clip;
    jf["dropped_invalid"] = f.dropped_invalid;
    if (f.quantization && !shared) jf["quantization"] = quant_to_json(*f.quantization);
    if (!f.attributes.empty()) {
      json ja = json::array();
      for (const AttributeQuantization& a : f.attributes) ja.push_back(attribute_to_json(a));
      jf["attributes"] = std::move(ja);
    }
    std::vector<const ChunkRecord*> chunks;
    for (const ChunkRecord& c : f.chunks) chunks.push_back(&c);
    std::stable_sort(chunks.begin(), chunks.end(),
                     [](const ChunkRecord* a, const ChunkRecord* b) { return a->brick < b->brick; });
    json jc = json::array();
    for (const ChunkRecord* c : chunks) jc.push_back(record_json(*c, false));
    jf["chunks"] = std::move(jc);
    if (!f.points.empty()) {
      std::vector<const ChunkRecord*> pts;
      for (const ChunkRecord& c : f.points) pts.push_back(&c);
      std::stable_sort(pts.begin(), pts.end(), [](const ChunkRecord* a, const ChunkRecord* b) {
        return a->brick < b->brick;
      });
      json jp = json::array();
      for (const ChunkRecord* c : pts) jp.push_back(record_json(*c, true));
      jf["points"] = std::move(jp);
    }
    if (!f.regions.empty()) {
      std::vector<const RegionRecord*> regs;
      for (const RegionRecord& r : f.regions) regs.push_back(&r);
      std::stable_sort(regs.begin(), regs.end(), [](const RegionRecord* a, const RegionRecord* b) {
        return a->region < b->region;
      });
      json jr = json::array();
      for (const RegionRecord* r : regs)
        jr.push_back({{"region", index3_json(r->region)},
                      {"bricks", r->bricks},
                      {"lod", lod_records_json(r->lod)}});
      jf["lod_regions"] = std::move(jr);
    }
    std::vector<Index3> empty = f.empty_bricks;
    std::sort(empty.begin(), empty.end());
    json je = json::array();
    for (const Index3& b : empty) je.push_back(index3_json(b));
    jf["empty_bricks"] = std::move(je);
    frames.push_back(std::move(jf));
  }
  j["frames"] = std::move(frames);
}

void from_json(const json& j, Manifest& m) {
  if (!j.is_object()) bad("top level", "expected a JSON object");
  auto fmt = j.find("format");
  if (fmt == j.end() || !fmt->is_string() || fmt->get<std::string>() != kManifestFormat)
    bad("format", std::string("not a surfstream mesh cache (expected \"") + kManifestFormat + "\")");
  const json& ver = field(j, "version", "");
  if (!ver.is_number_integer() ||
      (ver.get<int64_t>() != kManifestVersion && ver.get<int64_t>() != kManifestVersionPoints))
    bad("version", "unsupported version " + ver.dump() + " (this build reads versions " +
                       std::to_string(kManifestVersion) + " and " +
                       std::to_string(kManifestVersionPoints) + ")");

  Manifest out;
  ManifestHeader& h = out.header;
  h.units = get_opt_string(j, "units", "");
  h.up_axis = get_opt_string(j, "up_axis", "");
  {
    const json& fps = field(j, "fps", "");
    if (!fps.is_null()) {
      if (!fps.is_number()) bad("fps", "expected a number or null");
      h.fps = fps.get<double>();
    }
  }
  const json& lat = field(j, "lattice", "");
  h.lattice.anchor = get_vec3(field(lat, "anchor", "lattice"), "lattice.anchor");
  h.lattice.dx = get_number(lat, "cell_size", "lattice");
  if (!(h.lattice.dx > 0.0)) bad("lattice.cell_size", "must be > 0");
  const int64_t bc = get_int(field(j, "brick_cells", ""), "brick_cells");
  if (bc < 1 || bc > (1 << 20)) bad("brick_cells", "must be a positive integer");
  h.brick_cells = int(bc);
  h.method = get_string(j, "method", "");
  h.parameters = field(j, "parameters", "");
  if (!h.parameters.is_object()) bad("parameters", "expected an object");
  const std::string hash = get_string(j, "parameters_hash", "");
  if (hash != parameters_hash(h.parameters))
    bad("parameters_hash", "does not match parameters (edited or corrupt manifest)");

  std::optional<Quantization> top;
  if (auto it = j.find("quantization"); it != j.end() && !it->is_null())
    top = quant_from_json(*it, "quantization");

  const json& frames = field(j, "frames", "");
  if (!frames.is_array()) bad("frames", "expected an array");
  for (size_t i = 0; i < frames.size(); ++i) {
    const json& jf = frames[i];
    const std::string w = "frames[" + std::to_string(i) + "]";
    FrameRecord f;
    f.index = get_int(field(jf, "index", w), w + ".index");
    f.source = get_string(jf, "source", w);
    const json& complete = field(jf, "complete", w);
    if (!complete.is_boolean()) bad(w + ".complete", "expected true or false");
    f.complete = complete.get<bool>();
    if (auto it = jf.find("time"); it != jf.end() && !it->is_null()) {
      if (!it->is_number()) bad(w + ".time", "expected a number");
      f.time = it->get<double>();
    }
    f.particles = get_count(jf, "particles", w);
    f.dropped_outside_clip = get_count(jf, "dropped_outside_clip", w);
    f.dropped_invalid = get_count(jf, "dropped_invalid", w);
    if (auto it = jf.find("quantization"); it != jf.end() && !it->is_null())
      f.quantization = quant_from_json(*it, w + ".quantization");
    else
      f.quantization = top;
    if (auto it = jf.find("attributes"); it != jf.end() && !it->is_null()) {
      if (!it->is_array()) bad(w + ".attributes", "expected an array");
      for (size_t k = 0; k < it->size(); ++k) {
        const std::string wa = w + ".attributes[" + std::to_string(k) + "]";
        f.attributes.push_back(attribute_from_json((*it)[k], wa));
        for (size_t l = 0; l + 1 < f.attributes.size(); ++l)
          if (f.attributes[l].name == f.attributes.back().name) bad(wa, "duplicate name");
      }
    }
    read_records(field(jf, "chunks", w), w + ".chunks", false, f.chunks);
    if (auto it = jf.find("points"); it != jf.end() && !it->is_null())
      read_records(*it, w + ".points", true, f.points);
    if (auto it = jf.find("lod_regions"); it != jf.end() && !it->is_null())
      read_region_records(*it, w + ".lod_regions", f.regions);
    const json& empty = field(jf, "empty_bricks", w);
    if (!empty.is_array()) bad(w + ".empty_bricks", "expected an array");
    for (const json& b : empty) f.empty_bricks.push_back(get_index3(b, w + ".empty_bricks"));
    std::sort(f.empty_bricks.begin(), f.empty_bricks.end());
    out.frames.push_back(std::move(f));
  }
  std::stable_sort(out.frames.begin(), out.frames.end(),
                   [](const FrameRecord& a, const FrameRecord& b) { return a.index < b.index; });
  for (size_t i = 1; i < out.frames.size(); ++i)
    if (out.frames[i].index == out.frames[i - 1].index)
      bad("frames", "duplicate frame index " + std::to_string(out.frames[i].index));
  m = std::move(out);
}

Manifest read_manifest(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(Stage::input, path.string() + ": cannot open: " + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw Error(Stage::input, path.string() + ": read failed");
  json j;
  try {
    j = json::parse(ss.str());
  } catch (const json::exception& e) {
    std::string msg = e.what();
    std::replace(msg.begin(), msg.end(), '\n', ' ');
    throw Error(Stage::input, path.string() + ": not valid JSON: " + msg);
  }
  try {
    Manifest m;
    from_json(j, m);
    return m;
  } catch (const Error& e) {
    throw Error(Stage::input, path.string() + ": " + e.what());
  } catch (const json::exception& e) {  // e.g. a number that does not fit the target type
    throw Error(Stage::input, path.string() + ": manifest: " + e.what());
  }
}

void write_manifest_atomic(const std::filesystem::path& path, const Manifest& m) {
  json j;
  to_json(j, m);
  // Invalid UTF-8 in a source path is replaced (U+FFFD) instead of failing the run.
  write_file_atomic(path, j.dump(1, ' ', false, json::error_handler_t::replace) + "\n");
}

}  // namespace surfstream
