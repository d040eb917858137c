// `surfstream serve`: see cache_server.h.
#include "io/cache_server.h"

#include <httplib.h>
#include <sys/stat.h>

#include <algorithm>
#include <atomic>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "engine/error.h"
#include "io/manifest.h"

namespace surfstream {
namespace fs = std::filesystem;

namespace {

/// A relative, '/'-separated path of plain names: no '..', '.', empty segment, leading '/',
/// backslash or control character.
bool plain_relative(const std::string& p) {
  if (p.empty() || p.front() == '/' || p.back() == '/') return false;
  size_t start = 0;
  while (start <= p.size()) {
    size_t end = p.find('/', start);
    if (end == std::string::npos) end = p.size();
    const std::string seg = p.substr(start, end - start);
    if (seg.empty() || seg == "." || seg == "..") return false;
    start = end + 1;
  }
  for (unsigned char c : p)
    if (c < 0x20 || c == 0x7f || c == '\\') return false;
  return true;
}

std::string read_whole(const fs::path& p, bool& ok) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  ok = bool(in) || in.eof();
  return ss.str();
}

/// Every "file" string inside the manifest's frames (chunks, points and any per-level records).
void collect_files(const nlohmann::json& j, std::set<std::string>& out) {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      if (it.key() == "file" && it->is_string()) out.insert(it->get<std::string>());
      else collect_files(*it, out);
    }
  } else if (j.is_array()) {
    for (const auto& v : j) collect_files(v, out);
  }
}

bool is_loopback(const std::string& host) {
  return host == "localhost" || host == "::1" || host == "[::1]" || host.rfind("127.", 0) == 0;
}

}  // namespace

std::string mime_type(const std::string& name) {
  static const std::pair<const char*, const char*> table[] = {
      {".html", "text/html; charset=utf-8"}, {".js", "text/javascript"},
      {".mjs", "text/javascript"},           {".css", "text/css"},
      {".json", "application/json"},         {".wasm", "application/wasm"},
      {".drc", "application/octet-stream"},  {".png", "image/png"},
      {".svg", "image/svg+xml"},             {".txt", "text/plain; charset=utf-8"},
      {".usda", "text/plain; charset=utf-8"}, {".usdz", "model/vnd.usdz+zip"},
      {".glb", "model/gltf-binary"}};
  const std::string ext = fs::path(name).extension().string();
  for (const auto& [e, m] : table)
    if (ext == e) return m;
  return "application/octet-stream";
}

std::vector<std::string> read_player_file_list(const fs::path& viewer_dir) {
  const fs::path list = viewer_dir / "files.txt";
  std::ifstream in(list);
  if (!in)
    throw Error(Stage::settings, list.string() +
                                     ": cannot open the player's file list (is --viewer the "
                                     "viewer/ directory?)");
  std::vector<std::string> files;
  std::string line;
  while (std::getline(in, line)) {
    line.erase(std::find(line.begin(), line.end(), '#'), line.end());
    while (!line.empty() && (line.back() == ' ' || line.back() == '\t' || line.back() == '\r'))
      line.pop_back();
    size_t b = line.find_first_not_of(" \t");
    if (b == std::string::npos) continue;
    line = line.substr(b);
    if (!plain_relative(line))
      throw Error(Stage::settings, list.string() + ": unsafe path '" + line + "'");
    files.push_back(line);
  }
  return files;
}

struct CacheServer::Impl {
  CacheServerOptions o;
  std::set<std::string> player;  // relative to viewer_dir
  std::mutex mutex;
  std::set<std::string> cache_files;  // relative to cache_dir; guarded by mutex
  struct stat manifest_stat {};
  std::atomic<uint64_t> batch_bytes{0};  // batch bodies held now, all requests
  httplib::Server server;

  /// (Re)reads the manifest when it changed. Throws on a bad manifest at startup only.
  void load_manifest(bool first) {
    const fs::path mp = o.cache_dir / kManifestFileName;
    struct stat st {};
    if (::stat(mp.c_str(), &st) != 0) {
      if (first) throw Error(Stage::input, mp.string() + ": no manifest (not a surfstream cache)");
      return;
    }
    if (!first && st.st_size == manifest_stat.st_size &&
        st.st_mtim.tv_sec == manifest_stat.st_mtim.tv_sec &&
        st.st_mtim.tv_nsec == manifest_stat.st_mtim.tv_nsec)
      return;
    try {
      read_manifest(mp);  // validates (format, version, hashes, safe chunk paths)
      bool ok = false;
      const std::string text = read_whole(mp, ok);
      const nlohmann::json j = nlohmann::json::parse(text);
      std::set<std::string> files;
      if (auto it = j.find("frames"); it != j.end()) collect_files(*it, files);
      for (auto f = files.begin(); f != files.end();)
        f = plain_relative(*f) ? std::next(f) : files.erase(f);
      cache_files = std::move(files);
      manifest_stat = st;
    } catch (const std::exception&) {
      if (first) throw;  // later: keep serving the last good list
    }
  }
};

CacheServer::CacheServer(const CacheServerOptions& o) : impl_(std::make_unique<Impl>()) {
  impl_->o = o;
  for (const std::string& f : read_player_file_list(o.viewer_dir)) impl_->player.insert(f);
  if (!impl_->player.count("index.html"))
    throw Error(Stage::settings, (o.viewer_dir / "files.txt").string() + ": lists no index.html");
  std::lock_guard lock(impl_->mutex);
  impl_->load_manifest(true);
}

CacheServer::~CacheServer() = default;

std::vector<std::string> CacheServer::missing_player_files() const {
  std::vector<std::string> out;
  for (const std::string& f : impl_->player)
    if (!fs::is_regular_file(impl_->o.viewer_dir / f)) out.push_back(f);
  return out;
}

ServedFile CacheServer::resolve(const std::string& path) {
  ServedFile r;
  if (path.empty() || path.front() != '/') {
    r.status = 400;
    return r;
  }
  std::string rel = path.substr(1);
  if (rel.empty()) rel = "index.html";
  if (!plain_relative(rel)) {
    r.status = 400;
    return r;
  }
  fs::path file;
  if (rel.rfind("cache/", 0) == 0) {
    const std::string c = rel.substr(6);
    std::lock_guard lock(impl_->mutex);
    impl_->load_manifest(false);
    if (c != kManifestFileName && !impl_->cache_files.count(c)) return r;
    file = impl_->o.cache_dir / c;
  } else {
    if (!impl_->player.count(rel)) return r;
    file = impl_->o.viewer_dir / rel;
  }
  std::error_code ec;
  const fs::file_status st = fs::symlink_status(file, ec);
  if (ec || !fs::is_regular_file(st)) return r;  // absent, a directory or a symlink
  r.status = 200;
  r.file = file;
  r.mime = mime_type(file.filename().string());
  return r;
}

std::vector<ServedFile> CacheServer::resolve_batch(const std::vector<std::string>& names,
                                                   int& status, uint64_t* total) {
  std::vector<ServedFile> out;
  status = names.empty() ? 400 : names.size() > kMaxBatch ? 413 : 200;
  for (size_t k = 0; status == 200 && k < names.size(); ++k) {
    ServedFile f = resolve("/cache/" + names[k]);
    // The manifest itself is not a chunk: batches hold only files the manifest lists.
    if (f.status == 200 && names[k] == kManifestFileName) f.status = 404;
    if (f.status != 200) status = f.status;
    out.push_back(std::move(f));
  }
  uint64_t bytes = 0;  // a batch is read whole into memory: bounded
  for (const ServedFile& f : out) {
    std::error_code ec;
    bytes += fs::file_size(f.file, ec);
  }
  if (status == 200 && bytes > kMaxBatchBytes) status = 413;
  if (status != 200) out.clear();
  if (total) *total = status == 200 ? bytes : 0;
  return out;
}

int CacheServer::bind() {
  Impl& m = *impl_;
  // A browser keeps up to 6 connections per host open (plus speculative ones), each holding a
  // worker while idle: more workers than that.
  m.server.new_task_queue = [] { return new httplib::ThreadPool(16); };
  m.server.Get(R"(/.*)", [this](const httplib::Request& req, httplib::Response& res) {
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("Cache-Control", "no-cache");
    if (is_loopback(impl_->o.bind)) {  // DNS rebinding: a loopback server answers loopback names
      std::string host = req.get_header_value("Host");
      if (!host.empty() && host.front() == '[') host = host.substr(0, host.find(']') + 1);
      else host = host.substr(0, host.find(':'));
      if (!is_loopback(host)) {
        res.status = 403;
        res.set_content("forbidden host\n", "text/plain");
        return;
      }
    }
    if (req.path == "/cache/@batch") {  // many chunks in one response (the player's batches)
      // The names in order, repeats kept (httplib's own params drop repeated pairs).
      std::vector<std::string> names;
      const size_t q = req.target.find('?');
      const std::string query = q == std::string::npos ? "" : req.target.substr(q + 1);
      for (size_t b = 0; b < query.size();) {
        size_t e = query.find('&', b);
        if (e == std::string::npos) e = query.size();
        const std::string kv = query.substr(b, e - b);
        if (kv.rfind("f=", 0) == 0) names.push_back(httplib::detail::decode_url(kv.substr(2), true));
        b = e + 1;
      }
      int status = 0;
      uint64_t want = 0;
      const std::vector<ServedFile> files = resolve_batch(names, status, &want);
      // The body, reserved against the bytes all requests hold; released when the response
      // (and its provider) is gone.
      struct Body {
        std::atomic<uint64_t>& held;
        uint64_t reserved = 0;
        std::string bytes;
        explicit Body(std::atomic<uint64_t>& h) : held(h) {}
        ~Body() { held.fetch_sub(reserved); }
      };
      auto body = std::make_shared<Body>(impl_->batch_bytes);
      if (status == 200) {
        if (body->held.fetch_add(want) + want > kMaxBatchBytesInFlight) {
          body->held.fetch_sub(want);
          status = 503;
        } else {
          body->reserved = want;
          body->bytes.reserve(want);
        }
      }
      std::string sizes;
      for (size_t k = 0; status == 200 && k < files.size(); ++k) {
        bool ok = false;
        const std::string data = read_whole(files[k].file, ok);
        if (!ok) status = 500;
        body->bytes += data;
        sizes += (sizes.empty() ? "" : ",") + std::to_string(data.size());
      }
      res.set_header("X-Surfstream-Batch", "1");  // the player: this server has batches
      if (status != 200) {
        res.status = status;
        res.set_content(status == 400   ? "bad batch\n"
                        : status == 413 ? "batch too large\n"
                        : status == 503 ? "busy: too many batches at once\n"
                        : status == 500 ? "read failed\n"
                                        : "not found\n",
                        "text/plain");
        return;
      }
      const_cast<httplib::Request&>(req).ranges.clear();  // the whole batch, never a range of it
      res.set_header("X-Surfstream-Sizes", sizes);
      const size_t length = body->bytes.size();
      res.set_content_provider(length, "application/octet-stream",
                               [body](size_t offset, size_t n, httplib::DataSink& sink) {
                                 sink.write(body->bytes.data() + offset, n);
                                 return true;
                               });
      return;
    }
    const ServedFile f = resolve(req.path);
    if (f.status != 200) {
      res.status = f.status;
      res.set_content(f.status == 400 ? "bad path\n" : "not found\n", "text/plain");
      return;
    }
    // A sized content provider: httplib answers Range requests from it and never compresses it
    // (brotli at its default quality takes seconds for three.js's 1.5 MB).
    auto in = std::make_shared<std::ifstream>(f.file, std::ios::binary);
    std::error_code ec;
    const uintmax_t size = fs::file_size(f.file, ec);
    if (!*in || ec) {
      res.status = 500;
      res.set_content("read failed\n", "text/plain");
      return;
    }
    if (!req.ranges.empty()) {
      // httplib 0.11 trusts the ranges: clamp them to the file (RFC 9110 §14.1.2) or refuse (416).
      httplib::Ranges ok;
      const int64_t n = int64_t(size);
      for (auto [first, last] : req.ranges) {
        if (first < 0) {  // suffix "-N": the last N bytes
          if (last <= 0) continue;
          first = std::max<int64_t>(0, n - last);
          last = n - 1;
        } else {
          if (first >= n) continue;
          last = (last < 0 || last >= n) ? n - 1 : last;
          if (last < first) continue;
        }
        ok.emplace_back(first, last);
      }
      if (ok.empty()) {
        res.status = 416;
        res.set_header("Content-Range", "bytes */" + std::to_string(size));
        return;
      }
      const_cast<httplib::Request&>(req).ranges = std::move(ok);  // a non-const object in httplib
    }
    if (size == 0) {
      res.set_content("", f.mime.c_str());
      return;
    }
    res.set_content_provider(
        size_t(size), f.mime,
        [in](size_t offset, size_t length, httplib::DataSink& sink) {
          char buf[1 << 16];
          in->clear();
          in->seekg(std::streamoff(offset));
          const size_t n = std::min(length, sizeof(buf));
          in->read(buf, std::streamsize(n));
          const std::streamsize got = in->gcount();
          return got > 0 && sink.write(buf, size_t(got));
        });
  });
  const int port = m.o.port == 0 ? m.server.bind_to_any_port(m.o.bind.c_str())
                                 : (m.server.bind_to_port(m.o.bind.c_str(), m.o.port) ? m.o.port : -1);
  if (port <= 0)
    throw Error(Stage::output, "serve: cannot listen on " + m.o.bind + ":" +
                                   std::to_string(m.o.port) + " (address in use or invalid)");
  return port;
}

void CacheServer::run() { impl_->server.listen_after_bind(); }

void CacheServer::stop() { impl_->server.stop(); }

}  // namespace surfstream
