// `surfstream serve`: only the player's listed files and the manifest's files are served; '..',
// absolute and malformed paths, unlisted files, directories and foreign Host headers are refused;
// ranges and MIME types are right; the socket listens on loopback by default; SIGTERM stops it
// with exit 0. The animated demo's frames differ. The browser test is viewer/test/player_test.mjs.
#include <catch2/catch.hpp>

#include <arpa/inet.h>
#include <httplib.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <chrono>
#include <csignal>
#include <regex>
#include <thread>

#include <nlohmann/json.hpp>

#include "cli_helpers.h"
#include "io/cache_server.h"
#include "io/manifest.h"

using namespace surfstream;
using namespace surfstream::testing;
namespace fs = std::filesystem;

namespace {

/// A tiny cache (one frame of a small ball) plus a fake player directory.
struct Fixture {
  fs::path dir, cache, viewer;
  std::string chunk;  // one listed chunk file
  Fixture() {
    dir = fresh_dir("serve");
    cache = dir / "cache";
    viewer = dir / "viewer";
    RunResult r = run_cli("reconstruct scene:ball:3000 -r 0.01 --brick-cells 16 --quiet -o " +
                          cache.string());
    INFO(r.err);
    REQUIRE(r.code == 0);
    fs::create_directories(viewer / "lib");
    std::ofstream(viewer / "files.txt") << "# test player\nindex.html\nlib/app.js\nlib/decoder.wasm\n";
    std::ofstream(viewer / "index.html") << "<!doctype html><title>t</title>";
    std::ofstream(viewer / "lib/app.js") << "export const x = 1;\n";
    std::ofstream(viewer / "lib/decoder.wasm") << "\0asm";
    std::ofstream(viewer / "secret.txt") << "not listed";
    std::ofstream(cache / "secret.txt") << "not in the manifest";
    const Manifest m = read_manifest(cache / kManifestFileName);
    REQUIRE(m.frames.size() == 1);
    REQUIRE(m.frames[0].chunks.size() > 1);
    chunk = m.frames[0].chunks[0].file;
  }
  ~Fixture() { fs::remove_all(dir); }
};

/// Sends `request` verbatim on a fresh connection; returns the status code (0 on no answer).
int raw_status(int port, const std::string& request) {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    ::close(s);
    return 0;
  }
  (void)!::write(s, request.data(), request.size());
  char buf[256] = {};
  const ssize_t n = ::read(s, buf, sizeof(buf) - 1);
  ::close(s);
  int code = 0;
  if (n > 12) std::sscanf(buf, "HTTP/1.%*d %d", &code);
  return code;
}

int get_status(int port, const std::string& target) {
  return raw_status(port, "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
}

/// The local addresses (hex, as /proc/net/tcp{,6} writes them) of listening sockets on `port`.
std::vector<std::string> listening_addresses(int port) {
  std::vector<std::string> out;
  char hexport[8];
  std::snprintf(hexport, sizeof(hexport), "%04X", port);
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    std::ifstream t(table);
    std::string line;
    std::getline(t, line);  // header
    while (std::getline(t, line)) {
      std::istringstream ss(line);
      std::string slot, local, remote, st;
      ss >> slot >> local >> remote >> st;
      const size_t colon = local.rfind(':');
      if (st == "0A" && colon != std::string::npos && local.substr(colon + 1) == hexport)
        out.push_back(local.substr(0, colon));
    }
  }
  return out;
}

}  // namespace

TEST_CASE("serve: the resolver serves listed files only", "[serve]") {
  Fixture fx;
  CacheServerOptions o;
  o.cache_dir = fx.cache;
  o.viewer_dir = fx.viewer;
  CacheServer server(o);
  CHECK(server.missing_player_files().empty());
  auto status = [&](const std::string& p) { return server.resolve(p).status; };
  CHECK(status("/") == 200);
  CHECK(server.resolve("/").file == fx.viewer / "index.html");
  CHECK(server.resolve("/").mime == "text/html; charset=utf-8");
  CHECK(server.resolve("/lib/app.js").mime == "text/javascript");
  CHECK(server.resolve("/lib/decoder.wasm").mime == "application/wasm");
  CHECK(server.resolve("/cache/manifest.json").mime == "application/json");
  CHECK(server.resolve("/cache/" + fx.chunk).status == 200);
  CHECK(server.resolve("/cache/" + fx.chunk).mime == "application/octet-stream");
  // Not listed: 404.
  for (const char* p : {"/secret.txt", "/files.txt", "/cache/secret.txt", "/cache/frames",
                        "/cache/frames/000000", "/lib", "/cache", "/index.htm", "/cache/state"})
    CHECK(status(p) == 404);
  // Malformed: 400.
  for (std::string p : {"/../secret.txt", "/cache/../secret.txt", "/cache/../../etc/passwd",
                        "//etc/passwd", "/cache//etc/passwd", "/./index.html", "/lib/",
                        "/cache/frames/../manifest.json", "/lib\\app.js", "etc/passwd", ""})
    CHECK(status(p) == 400);
  CHECK(status("/cache/" + fx.chunk + "/..") == 400);
  // Batches (@batch): every name must be a file the manifest lists; the manifest is not one.
  const std::string chunk2 = read_manifest(fx.cache / kManifestFileName).frames[0].chunks[1].file;
  int st = 0;
  auto files = server.resolve_batch({fx.chunk, chunk2}, st);
  CHECK(st == 200);
  REQUIRE(files.size() == 2);
  CHECK(files[0].file == fx.cache / fx.chunk);
  CHECK(files[1].file == fx.cache / chunk2);
  const std::pair<std::vector<std::string>, int> bad_batches[] = {
      {{}, 400}, {{fx.chunk, "../secret.txt"}, 400}, {{"/etc/passwd"}, 400},
      {{fx.chunk, "secret.txt"}, 404}, {{"manifest.json"}, 404}, {{"frames"}, 404},
      {std::vector<std::string>(CacheServer::kMaxBatch + 1, fx.chunk), 413}};
  for (const auto& [names, code] : bad_batches) {
    CHECK(server.resolve_batch(names, st).empty());
    CHECK(st == code);
  }
  // A cache rewritten under a running server: the new manifest's files are served.
  RunResult r = run_cli("reconstruct scene:ball:3000 -r 0.01 --brick-cells 8 --quiet --overwrite -o " +
                        fx.cache.string());
  REQUIRE(r.code == 0);
  const Manifest m2 = read_manifest(fx.cache / kManifestFileName);
  const std::string added = m2.frames[0].chunks.back().file;
  REQUIRE(!fs::exists(fx.cache / fx.chunk));
  CHECK(status("/cache/" + added) == 200);
  CHECK(status("/cache/" + fx.chunk) == 404);
  // A chunk replaced by a symlink is not followed.
  const std::string linked = m2.frames[0].chunks.front().file;
  fs::path target = fx.cache / linked;
  fs::rename(target, fx.dir / "moved.drc");
  fs::create_symlink(fx.dir / "moved.drc", target);
  CHECK(status("/cache/" + linked) == 404);
}

TEST_CASE("serve: refuses a directory that is not a cache or has no player list", "[serve]") {
  Fixture fx;
  CacheServerOptions o;
  o.cache_dir = fx.dir;  // no manifest.json
  o.viewer_dir = fx.viewer;
  CHECK_THROWS_WITH(CacheServer(o), Catch::Contains("no manifest"));
  o.cache_dir = fx.cache;
  o.viewer_dir = fx.dir;  // no files.txt
  CHECK_THROWS_WITH(CacheServer(o), Catch::Contains("files.txt"));
  std::ofstream(fx.viewer / "files.txt") << "index.html\n../outside.txt\n";
  o.viewer_dir = fx.viewer;
  CHECK_THROWS_WITH(CacheServer(o), Catch::Contains("unsafe path"));
}

TEST_CASE("serve: over HTTP, loopback by default, SIGTERM exits 0", "[serve][cli]") {
  Fixture fx;
  const fs::path out = fx.dir / "serve.out", pidf = fx.dir / "serve.pid";
  const std::string cmd = "sh -c '" + std::string(SURFSTREAM_CLI_PATH) + " serve " +
                          fx.cache.string() + " --port 0 --viewer " + fx.viewer.string() + " >" +
                          out.string() + " 2>&1 </dev/null & echo $! >" + pidf.string() + "'";
  REQUIRE(std::system(cmd.c_str()) == 0);
  int port = 0;
  std::string printed;
  for (int i = 0; i < 200 && port == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    printed = slurp(out);
    std::smatch m;
    if (std::regex_search(printed, m, std::regex(R"(http://127\.0\.0\.1:(\d+)/)")))
      port = std::stoi(m[1]);
  }
  INFO(printed);
  REQUIRE(port > 0);
  const pid_t pid = std::stoi(slurp(pidf));
  CHECK(listening_addresses(port) == std::vector<std::string>{"0100007F"});  // 127.0.0.1 only

  httplib::Client c("127.0.0.1", port);
  auto index = c.Get("/");
  REQUIRE(index);
  CHECK(index->status == 200);
  CHECK(index->get_header_value("Content-Type") == "text/html; charset=utf-8");
  CHECK(index->body == slurp(fx.viewer / "index.html"));
  auto js = c.Get("/lib/app.js");
  REQUIRE(js);
  CHECK(js->get_header_value("Content-Type") == "text/javascript");
  auto man = c.Get("/cache/manifest.json");
  REQUIRE(man);
  CHECK(man->status == 200);
  CHECK(man->get_header_value("Content-Type") == "application/json");
  CHECK(man->body == slurp(fx.cache / "manifest.json"));
  const std::string bytes = slurp(fx.cache / fx.chunk);
  auto drc = c.Get(("/cache/" + fx.chunk).c_str());
  REQUIRE(drc);
  CHECK(drc->status == 200);
  CHECK(drc->get_header_value("Content-Type") == "application/octet-stream");
  CHECK(drc->body == bytes);
  REQUIRE(bytes.size() > 20);
  auto part = c.Get(("/cache/" + fx.chunk).c_str(), {{"Range", "bytes=4-11"}});
  REQUIRE(part);
  CHECK(part->status == 206);
  CHECK(part->body == bytes.substr(4, 8));
  auto tail = c.Get(("/cache/" + fx.chunk).c_str(), {{"Range", "bytes=-6"}});
  REQUIRE(tail);
  CHECK(tail->body == bytes.substr(bytes.size() - 6));
  auto beyond = c.Get(("/cache/" + fx.chunk).c_str(), {{"Range", "bytes=99999999-"}});
  REQUIRE(beyond);
  CHECK(beyond->status == 416);

  // Several chunks in one response, in the order asked, with their sizes.
  const std::string chunk2 = read_manifest(fx.cache / kManifestFileName).frames[0].chunks[1].file;
  const std::string bytes2 = slurp(fx.cache / chunk2);
  auto batch = c.Get(("/cache/@batch?f=" + fx.chunk + "&f=" + chunk2 + "&f=" + fx.chunk).c_str(),
                     {{"Range", "bytes=0-3"}});  // ranges do not apply to a batch
  REQUIRE(batch);
  CHECK(batch->status == 200);
  CHECK(batch->get_header_value("Content-Type") == "application/octet-stream");
  CHECK(batch->get_header_value("X-Surfstream-Sizes") ==
        std::to_string(bytes.size()) + "," + std::to_string(bytes2.size()) + "," +
            std::to_string(bytes.size()));
  CHECK(batch->body == bytes + bytes2 + bytes);

  // What must not be served, sent verbatim (no client-side normalisation).
  const std::pair<const char*, int> expected[] = {
      {"/cache/../secret.txt", 400}, {"/cache/%2e%2e/secret.txt", 400},
      {"/../../../../etc/passwd", 400}, {"//etc/passwd", 400}, {"/cache/%2Fetc%2Fpasswd", 400},
      {"/cache/frames/", 400}, {"/cache/", 400}, {"/cache/secret.txt", 404}, {"/secret.txt", 404},
      {"/files.txt", 404}, {"/cache/frames", 404}, {"/", 200},
      {"/cache/@batch", 400}, {"/cache/@batch?f=..%2Fsecret.txt", 400},
      {"/cache/@batch?f=secret.txt", 404}, {"/cache/@batch?f=manifest.json", 404},
      {"/@batch?f=manifest.json", 404}};
  for (const auto& [target, status] : expected) {
    INFO(target);
    CHECK(get_status(port, target) == status);
  }
  CHECK(raw_status(port, "POST /cache/manifest.json HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                         "Content-Length: 0\r\nConnection: close\r\n\r\n") != 200);
  CHECK(raw_status(port, "GET / HTTP/1.1\r\nHost: attacker.example\r\nConnection: close\r\n\r\n") ==
        403);
  CHECK(raw_status(port, "GET / HTTP/1.1\r\nHost: localhost:1\r\nConnection: close\r\n\r\n") == 200);

  REQUIRE(::kill(pid, SIGTERM) == 0);
  bool gone = false;
  for (int i = 0; i < 100 && !gone; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    gone = ::kill(pid, 0) != 0;
  }
  CHECK(gone);
  CHECK(slurp(out).find("stopped (SIGTERM)") != std::string::npos);
}

TEST_CASE("demo --frames writes an animated sequence and says how to serve it", "[serve][cli]") {
  const fs::path d = fresh_dir("demo_frames");
  RunResult r = run_cli("demo -o " + (d / "out").string() +
                        " --frames 3 --scene scene:dambreak:4000 --threads 2");
  INFO(r.err);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("surfstream serve " + (d / "out").string()) != std::string::npos);
  const Manifest m = read_manifest(d / "out" / kManifestFileName);
  REQUIRE(m.frames.size() == 3);
  CHECK(m.header.fps == 24.0);
  std::vector<uint64_t> bytes;
  for (const FrameRecord& f : m.frames) {
    CHECK(f.complete);
    CHECK(f.source == "scene:dambreak:4000:frame=" + std::to_string(f.index));
    uint64_t b = 0;
    for (const ChunkRecord& c : f.chunks) b += c.bytes;
    bytes.push_back(b);
  }
  CHECK((bytes[0] != bytes[1] && bytes[1] != bytes[2]));  // the scene moves
  fs::remove_all(d);
}
