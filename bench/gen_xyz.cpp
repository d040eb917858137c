// gen_xyz — writes a generated scene as a raw float32 xyz file (12 bytes per particle, no header),
// streaming: the scene is produced in bounded blocks (SceneGenerator) and written block by block,
// so memory stays O(block) whatever COUNT is. Used by bench/bench_ooc.sh to make large inputs.
//
//   gen_xyz OUT.xyz COUNT [--radius R] [--scene NAME] [--jitter J]
//
// Defaults: scene "dambreak", radius 0.01, jitter 0.3 (fraction of r). COUNT accepts K/M/G
// suffixes (10M = 10,000,000). The generator scales its shape to COUNT, so the actual count
// differs a little; it is printed ("particles N") together with the bytes written.
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "engine/particles.h"
#include "engine/scenes.h"

namespace {

[[noreturn]] void usage(const char* msg) {
  if (msg) std::fprintf(stderr, "gen_xyz: %s\n", msg);
  std::fprintf(stderr,
               "usage: gen_xyz OUT.xyz COUNT [--radius R] [--scene NAME] [--jitter J]\n"
               "  COUNT may end in K, M or G (powers of 1000)\n");
  std::exit(2);
}

uint64_t parse_count(const std::string& s) {
  if (s.empty()) usage("empty COUNT");
  char* end = nullptr;
  double v = std::strtod(s.c_str(), &end);
  std::string suffix(end);
  double mul = 1;
  if (suffix == "k" || suffix == "K") mul = 1e3;
  else if (suffix == "m" || suffix == "M") mul = 1e6;
  else if (suffix == "g" || suffix == "G") mul = 1e9;
  else if (!suffix.empty()) usage(("bad COUNT '" + s + "'").c_str());
  if (!(v > 0)) usage(("COUNT must be positive: '" + s + "'").c_str());
  return uint64_t(v * mul + 0.5);
}

double parse_double(const char* s, const char* what) {
  char* end = nullptr;
  double v = std::strtod(s, &end);
  if (!end || *end || end == s) usage((std::string("bad ") + what + " '" + s + "'").c_str());
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> pos;
  surfstream::SceneSpec spec;
  spec.name = "dambreak";
  spec.radius = 0.01;
  spec.jitter = 0.3;
  spec.ids = false;  // positions only
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto value = [&](const char* what) -> const char* {
      if (i + 1 >= argc) usage((a + " needs a value").c_str());
      (void)what;
      return argv[++i];
    };
    if (a == "--radius") spec.radius = parse_double(value("radius"), "radius");
    else if (a == "--jitter") spec.jitter = parse_double(value("jitter"), "jitter");
    else if (a == "--scene") spec.name = value("scene");
    else if (a == "-h" || a == "--help") usage(nullptr);
    else if (a.size() > 1 && a[0] == '-' && a != "-") usage(("unknown option " + a).c_str());
    else pos.push_back(a);
  }
  if (pos.size() != 2) usage("need OUT.xyz and COUNT");
  if (!(spec.radius > 0)) usage("--radius must be > 0");
  spec.count = parse_count(pos[1]);
  const std::string out = pos[0];

  try {
    surfstream::SceneGenerator gen(spec);
    // Write to OUT.tmp and rename at the end, so an interrupted run never leaves a short file
    // that a cache-checking caller would take as complete.
    const std::string tmp = out + ".tmp";
    std::FILE* f = std::fopen(tmp.c_str(), "wb");
    if (!f) {
      std::fprintf(stderr, "gen_xyz: cannot open %s: %s\n", tmp.c_str(), std::strerror(errno));
      return 1;
    }
    std::vector<char> iobuf(1 << 20);
    std::setvbuf(f, iobuf.data(), _IOFBF, iobuf.size());
    surfstream::ParticleBlock block;
    std::vector<float> buf;
    uint64_t n = 0;
    const size_t kBlock = size_t(1) << 16;
    for (;;) {
      size_t got = gen.next(block, kBlock);
      if (got == 0 || block.size() == 0) break;
      const size_t m = block.size();
      buf.resize(3 * m);
      for (size_t i = 0; i < m; ++i) {
        buf[3 * i + 0] = float(block.x[i]);
        buf[3 * i + 1] = float(block.y[i]);
        buf[3 * i + 2] = float(block.z[i]);
      }
      if (std::fwrite(buf.data(), sizeof(float), buf.size(), f) != buf.size()) {
        std::fprintf(stderr, "gen_xyz: write to %s failed: %s\n", tmp.c_str(),
                     std::strerror(errno));
        std::fclose(f);
        std::remove(tmp.c_str());
        return 1;
      }
      n += m;
    }
    if (std::fclose(f) != 0) {
      std::fprintf(stderr, "gen_xyz: closing %s failed: %s\n", tmp.c_str(), std::strerror(errno));
      std::remove(tmp.c_str());
      return 1;
    }
    if (std::rename(tmp.c_str(), out.c_str()) != 0) {
      std::fprintf(stderr, "gen_xyz: rename %s -> %s failed: %s\n", tmp.c_str(), out.c_str(),
                   std::strerror(errno));
      return 1;
    }
    std::printf("particles %llu bytes %llu scene %s requested %llu radius %g jitter %g -> %s\n",
                (unsigned long long)n, (unsigned long long)(n * 12), spec.name.c_str(),
                (unsigned long long)spec.count, spec.radius, spec.jitter, out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gen_xyz: %s\n", e.what());
    return 1;
  }
}
