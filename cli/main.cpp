// surfstream — the command-line front end: parses options, runs a job, prints a summary.
// Subcommands: reconstruct, export, info, verify, demo, serve (cli/serve_command.h). Errors
// print one line "surfstream: <stage>: …" and exit 1 for bad input/settings/output, 2 for a
// malformed command line ("usage"), and 130/143 after SIGINT/SIGTERM (the cache is resumable);
// an input that crashes libhdf5 or OpenVDB gives one "surfstream: input:" line and exit 1.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include "cli/serve_command.h"
#include "engine/error.h"
#include "io/atomic_file.h"
#include "io/chunk_cache.h"
#include "io/job/shard.h"
#include "io/job/signals.h"
#include "io/mpi/mpi_session.h"
#include "io/memory_budget.h"
#include "io/mesh_export.h"
#include "io/reconstruct.h"
#include "io/verify.h"

using namespace surfstream;

namespace {

std::vector<double> parse_numbers(const std::string& text, size_t n, const char* what) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      v.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw Error(Stage::settings, std::string(what) + ": '" + text + "' is not a number list");
    }
  }
  if (v.size() != n)
    throw Error(Stage::settings, std::string(what) + " needs " + std::to_string(n) +
                                     " comma-separated numbers, got '" + text + "'");
  for (double x : v)
    if (!std::isfinite(x)) throw Error(Stage::settings, std::string(what) + " must be finite");
  return v;
}

Box3 parse_box(const std::string& text, const char* what) {
  auto v = parse_numbers(text, 6, what);
  return {{v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
}

void print_summary(const ReconstructSummary& s, const ReconstructOptions& o) {
  double secs = s.stats.value("seconds_total", 0.0);
  std::printf(
      "surfstream: %zu frame(s), %llu particles -> %llu triangles in %llu chunks, %.2f MB "
      "(%.2f bytes/triangle), %.2f s, peak RSS %.0f MB -> %s\n",
      s.frames_done, (unsigned long long)s.particles, (unsigned long long)s.triangles,
      (unsigned long long)s.chunks, double(s.bytes) / 1e6,
      s.triangles ? double(s.bytes) / double(s.triangles) : 0.0, secs,
      double(s.stats.value("peak_rss_bytes", uint64_t(0))) / 1e6, o.outdir.string().c_str());
  if (!o.spray.empty())
    std::printf("surfstream: spray: %llu particles (%.2f %%) -> %llu points, %llu clusters "
                "merged across bricks%s\n",
                (unsigned long long)s.spray_particles,
                s.particles ? 100.0 * double(s.spray_particles) / double(s.particles) : 0.0,
                (unsigned long long)s.spray_points_written, (unsigned long long)s.spray_merged,
                o.spray == "keep" ? " (kept in the surface)" : "");
  if (s.frames_skipped)
    std::printf("surfstream: %zu frame(s) skipped (unreadable)\n", s.frames_skipped);
}

void add_reconstruct_options(CLI::App* c, ReconstructOptions& o, std::string& frames,
                             std::string& clip, std::string& domain, std::string& anchor,
                             double& smoothing_length, std::string& memory_limit,
                             bool input_required) {
  if (input_required)
    c->add_option("INPUT", o.input,
                  "particle file, frame pattern (frame_{:04}.bgeo) or scene:NAME[:COUNT]")
        ->required();
  c->add_option("-o,--output", o.outdir, "output cache directory")->required(input_required);
  c->add_option("--particle-radius,-r", o.particle_radius, "particle radius r (world units)")
      ->required(input_required);
  c->add_option("--method", o.method, "field method: zb05, ssp07, sph, anisotropic, apkg07");
  c->add_option("--apkg-sweeps", o.method_options.apkg_sweeps,
                "apkg07: redistancing sweeps after the initialisation (2)");
  c->add_option("--apkg-d-cap", o.method_options.apkg_d_cap,
                "apkg07: cap on per-particle distances, multiples of r (kernel radius K)");
  c->add_flag_callback("--apkg-no-carry", [&o] { o.method_options.apkg_carry = false; },
                       "apkg07: do not carry d_i between frames by particle id");
  c->add_option("--ssp-t-low", o.method_options.ssp_t_low, "ssp07: EVmax below keeps full radius (0.4)");
  c->add_option("--ssp-t-high", o.method_options.ssp_t_high, "ssp07: EVmax at/above removes it (3.5)");
  c->add_option("--aniso-kr", o.method_options.aniso_kr, "anisotropic: max anisotropy k_r (4)");
  c->add_option("--aniso-kn", o.method_options.aniso_kn, "anisotropic: sparse isotropic scale k_n (0.5)");
  c->add_option("--aniso-neighbors", o.method_options.aniso_neighbors,
                "anisotropic: N_eps, anisotropic above this neighbour count (-1 = scale-free floor(N_full/4): 8 at K=4)");
  c->add_option("--aniso-lambda", o.method_options.aniso_lambda, "anisotropic: centre smoothing (0.9)");
  c->add_option("--aniso-max-stretch", o.method_options.aniso_max_stretch,
                "anisotropic: clamp on kernel stretch, bounds the halo (0 = Yu-Turk bound)");
  c->add_flag_callback("--aniso-no-compensation", [&o] { o.method_options.aniso_compensate = false; },
                       "anisotropic: plain Yu-Turk centre smoothing (surface ~2.3 r inside)");
  c->add_option("--aniso-compensation-cap", o.method_options.aniso_compensation_cap,
                "anisotropic: compensation at most this multiple of a flat lattice's shift "
                "(1; 1.15 also takes back the curvature shrink)");
  c->add_option("--kernel-radius", o.kernel_radius, "kernel support radius in multiples of r (4)");
  c->add_option("--smoothing-length,-l", smoothing_length,
                "splashsurf-style smoothing length l; support 2·l·r (same as --kernel-radius 2l)");
  c->add_option("--cell-size,-c", o.cell_size, "marching cubes cell size in multiples of r (0.5)");
  c->add_option("--iso", o.iso, "iso value (default per method; zb05: 0)");
  c->add_option("--brick-cells", o.brick_cells, "cells per brick edge (default 64)");
  c->add_option("--threads", o.threads, "worker threads (0 = all cores)");
  c->add_option("--grid-smoothing", o.grid_smoothing, "passes of node-grid smoothing (0)");
  c->add_option("--grid-smoothing-mode", o.grid_smoothing_mode,
                "box, gaussian or min (keep the smoothed value only where lower)");
  c->add_option("--pde-smoothing", o.pde_smoothing,
                "Foster–Fedkiw reinitialisation/smoothing iterations (0)");
  c->add_option("--pde-sign", o.pde_sign, "PDE smoothed sign: classic or peng");
  c->add_option("--normals", o.normals,
                "per-vertex normals: none, field (analytic gradient), area (area-weighted face "
                "normals at the final, smoothed positions), grid (node-grid gradient) or sph "
                "(SPH colour-field gradient)");
  c->add_option("--normal-smoothing", o.normal_smoothing,
                "normal smoothing iterations (each averages a vertex normal with its 1-ring's, "
                "renormalised; 0 = off; needs --normals)");
  c->add_option("--sharp-features", o.sharp_features,
                "Extended Marching Cubes: feature vertices where normals spread beyond ANGLE "
                "degrees (default 30 when given without a value; off without the option)")
      ->expected(0, 1)
      ->default_str("30");
  c->add_option("--sharp-gradients", o.sharp_gradients,
                "Hermite normals of --sharp-features: grid (node-grid gradient) or field (the "
                "method's analytic gradient, zb05)");
  c->add_option("--boundary", o.boundary, "solid walls: box:x0,y0,z0,x1,y1,z1 (fluid stays inside)");
  c->add_option("--boundary-vdb", o.boundary_vdb,
                "solid obstacles: an OpenVDB FloatGrid level set (negative inside the solid)");
  c->add_option("--boundary-mode", o.boundary_mode,
                "closed (keep the faces on the wall) or open (drop them, for rendering)");
  c->add_option("--mesh-smoothing", o.mesh_smoothing,
                "mesh smoothing iterations after marching cubes (0 = off; splashsurf uses 25)");
  c->add_option("--mesh-smoothing-method", o.mesh_smoothing_method,
                "laplacian, taubin (lambda 0.5 / mu -0.53, keeps volume), weighted "
                "(laplacian weighted by the particle neighbour count) or chebyshev (twiced "
                "Chebyshev low-pass: long waves, no shrinkage)");
  c->add_option("--constrained-smoothing", o.constrained_smoothing,
                "mesh smoothing iterations kept between the particles' envelopes: each step is "
                "projected back to >= --envelope-inner from every particle and <= "
                "--envelope-outer from the nearest (0 = off)");
  c->add_option("--envelope-inner", o.envelope_inner,
                "constrained smoothing: inner envelope radius in multiples of r (0.5)");
  c->add_option("--envelope-outer", o.envelope_outer,
                "constrained smoothing: outer envelope radius in multiples of r (2.0)");
  c->add_option("--coarse-fit", o.coarse_fit,
                "two-level smoothing: before the mesh or constrained smoothing steps, move every "
                "vertex by its 2 r coarse cells' offsets to algebraic spheres fitted within this "
                "radius in multiples of r (following the lattice facets' width; 0 = off, 32 "
                "measured)");
  c->add_option("--attributes", o.attributes,
                "particle attributes interpolated onto the vertices and stored in the chunks: "
                "velocity, density (comma-separated)")
      ->delimiter(',')
      ->check(CLI::IsMember({"velocity", "density"}));
  c->add_option("--frames", frames, "frame range A:B[:step] for a pattern INPUT");
  c->add_option("--input-format", o.input_format, "force the input format (ply, xyz, xyz64, bgeo, vtk, vtu, vtp, "
                 "pvtu, pvtp, pvd, csv, vdb, npy, npz, hdf5)");
  c->add_option("--npz-key", o.npz_key, "the .npz member holding the N×3 positions (default: pos, positions, "
                "points, xyz or x, else the only N×3 array)");
  c->add_option("--h5-path", o.h5_path, "HDF5: the group (x, y, z datasets) or N×3 dataset to read "
                "(default: every Step#N group of an H5Part file, as a sequence)");
  c->add_option("--clip-box", clip, "drop particles outside x0,y0,z0,x1,y1,z1");
  c->add_option("--domain", domain, "quantization domain x0,y0,z0,x1,y1,z1 for the sequence");
  c->add_option("--anchor", anchor, "world position x,y,z of lattice node (0,0,0)");
  c->add_flag("--drop-invalid", o.drop_invalid, "skip particles with NaN/Inf coordinates");
  c->add_flag("--strict", o.strict, "a missing or unreadable frame of a sequence is fatal");
  c->add_flag("--overwrite", o.overwrite, "replace an existing cache in the output directory");
  c->add_flag("--resume", o.resume,
              "continue an interrupted run (or extend a sequence) in an existing cache made with "
              "the same parameters");
  c->add_flag("--fresh-state", o.fresh_state,
              "with --temporal or spray hysteresis: let a run starting after the sequence's first "
              "frame (no saved state of the frame before) start the state fresh instead of refusing");
  c->add_option("--shard", o.shard,
                "I/N or auto (Slurm array task / mpirun rank): compute shard I of N's bricks; "
                "the last shard composes manifest.json (docs/cluster.md)");
  c->add_flag("--temporal", o.temporal,
              "filter particle positions by id across frames (predicted by the neighbours' "
              "motion or the particle's own; needs ids; state kept in OUTDIR/state)");
  c->add_option("--temporal-alpha", o.temporal_alpha,
                "--temporal: weight of the measured position, (0, 1] (0.03 neighbours, 0.35 "
                "particle)");
  c->add_option("--temporal-beta", o.temporal_beta,
                "--temporal: weight of the velocity correction, [0, 1) (0.05)");
  c->add_option("--temporal-gamma", o.temporal_gamma,
                "--temporal: weight of the acceleration correction, [0, 1); 0 = alpha-beta (0)");
  c->add_option("--temporal-bound", o.temporal_bound,
                "--temporal: max distance of a filtered position from the measured one, "
                "multiples of r (1 neighbours, 0.5 particle)");
  c->add_option("--temporal-predict", o.temporal_predict,
                "--temporal: what predicts a particle's next position: neighbours (the affine "
                "motion fitted to its neighbours' displacements by id: jitter damped, rigid "
                "motion without lag), particle (its own alpha-beta trend or input velocity) or "
                "auto (particle with --fps and input velocities, else neighbours) (auto)");
  c->add_option("--temporal-radius", o.temporal_radius,
                "--temporal neighbours: support radius of the motion fit, multiples of r (10)");
  c->add_option("--temporal-velocity", o.temporal_velocity,
                "--temporal: what predicts the next position: auto (the velocity attribute when "
                "present and --fps is given, else estimate), estimate (trend of the filtered "
                "positions) or input (the velocity attribute; needs --fps) (auto)");
  c->add_option("--lod", o.lod,
                "also store N coarser levels of detail per chunk (meshoptimizer, brick borders "
                "kept; measured error in the manifest) (0 = off, up to 8)");
  c->add_option("--lod-region", o.lod_region,
                "with --lod: store each coarser level merged per R x R x R bricks (one chunk per "
                "region and level, only the region's outer border kept): 1 (per brick), 2, 4 or 8 (1)");
  c->add_option("--merged", o.merged, "also write the welded mesh (.ply/.obj; {} per frame)");
  c->add_option("--field-vdb", o.field_vdb,
                "also write the field's narrow band (|phi| < 3 dx) as an OpenVDB level set "
                "({} per frame)");
  c->add_option("--spray", o.spray,
                "spray extraction: particles in clusters smaller than --spray-min-cluster become "
                "point chunks; 'remove' (the default when given alone) takes them out of the "
                "surface, 'keep' leaves them in")
      ->expected(0, 1)
      ->default_str("remove");
  c->add_option("--spray-min-cluster", o.spray_min_cluster,
                "clusters with fewer particles are spray (16)");
  c->add_option("--spray-hysteresis", o.spray_hysteresis,
                "spray: a particle's class changes only after the other class held K "
                "consecutive frames (by id; 1 = off) (2)");
  c->add_option("--spray-link", o.spray_link,
                "spray: particles closer than this (multiples of r) are linked (kernel support)");
  c->add_option("--spray-rejoin-link", o.spray_rejoin_link,
                "spray (with hysteresis): a spray particle rejoins the fluid only in a cluster "
                "of N at this shorter link (multiples of r; = --spray-link: off) (2.5)");
  c->add_option("--stats-json", o.stats_json,
                "write timings, counts and peak RSS as JSON ({rank}: the MPI rank)");
  c->add_flag("--quiet,-q", o.quiet, "no progress or summary output");
  c->add_option("--memory-limit", memory_limit,
                "hard memory limit, e.g. 512M or 4G (default: half of RAM or the cgroup limit)");
  c->add_option("--work-dir", o.work_dir, "directory for spill files (default: next to OUTDIR)");
  c->add_flag("--keep-work", o.keep_work, "keep the spill files after the run");
  c->add_option("--units", o.units, "length unit recorded in the manifest (e.g. m)");
  c->add_option("--up-axis", o.up_axis, "up axis recorded in the manifest (x, y or z)")
      ->check(CLI::IsMember({"x", "y", "z"}));
  c->add_option("--fps", o.fps, "frames per second recorded in the manifest");
}

void finish_options(ReconstructOptions& o, const std::string& frames, const std::string& clip,
                    const std::string& domain, const std::string& anchor,
                    double smoothing_length, const std::string& memory_limit) {
  if (!memory_limit.empty()) o.memory_limit = parse_size(memory_limit);
  if (!frames.empty()) o.frames = parse_frame_range(frames);
  if (!clip.empty()) o.clip_box = parse_box(clip, "--clip-box");
  if (!domain.empty()) o.domain = parse_box(domain, "--domain");
  if (!anchor.empty()) {
    auto v = parse_numbers(anchor, 3, "--anchor");
    o.anchor = {v[0], v[1], v[2]};
  }
  if (smoothing_length != 0) o.kernel_radius = 2 * smoothing_length;
}

int run_and_report(const ReconstructOptions& o) {
  ReconstructSummary s = run_reconstruct(o);
  if (!o.stats_json.empty()) {
    // Under mpirun "{rank}" in the path becomes the rank (else the ranks share one file).
    std::string path = o.stats_json;
    const size_t at = path.find("{rank}");
    if (at != std::string::npos)
      path.replace(at, 6, std::to_string(mpi_world() ? mpi_world()->rank : 0));
    write_file_atomic(path, s.stats.dump(2) + "\n");
  }
  if (!o.quiet) print_summary(s, o);
  return 0;
}

int info(const std::string& dir) {
  ChunkCacheReader cache(dir);
  const Manifest& m = cache.manifest();
  const ManifestHeader& h = m.header;
  bool has_points = false;
  for (const FrameRecord& f : m.frames) has_points = has_points || !f.points.empty();
  std::printf("surfstream cache %s (format %s v%d)\n", dir.c_str(), kManifestFormat,
              has_points ? kManifestVersionPoints : kManifestVersion);
  std::printf("  method %s, cell size %g, anchor (%g, %g, %g), brick %d cells\n",
              h.method.c_str(), h.lattice.dx, h.lattice.anchor[0], h.lattice.anchor[1],
              h.lattice.anchor[2], h.brick_cells);
  std::printf("  parameters hash %s\n", parameters_hash(h.parameters).c_str());
  if (auto q = m.shared_quantization())
    std::printf("  quantization origin (%g, %g, %g) range %g, %d bits, step %g\n", q->origin[0],
                q->origin[1], q->origin[2], q->range, q->bits, q->step);
  std::printf("  %zu frame(s)\n", m.frames.size());
  for (const FrameRecord& f : m.frames) {
    uint64_t tris = 0, bytes = 0;
    for (const ChunkRecord& c : f.chunks) {
      tris += c.triangles;
      bytes += c.bytes;
    }
    std::printf("  frame %lld: %s, %llu particles, %zu chunks, %zu empty bricks, %llu triangles, "
                "%.2f MB  (%s)\n",
                (long long)f.index, f.complete ? "complete" : "INCOMPLETE",
                (unsigned long long)f.particles, f.chunks.size(), f.empty_bricks.size(),
                (unsigned long long)tris, double(bytes) / 1e6, f.source.c_str());
    for (int l = 1; l <= frame_lod_levels(f); ++l) {  // reconstruct --lod
      uint64_t lt = 0, lb = 0;
      double err = 0;
      auto add = [&](const LodRecord& r) {
        lt += r.triangles;
        lb += r.bytes;
        err = std::max(err, r.error_dx);
      };
      for (const ChunkRecord& c : f.chunks)
        if (f.regions.empty()) add(c.lod[size_t(l) - 1]);
      for (const RegionRecord& r : f.regions) add(r.lod[size_t(l) - 1]);
      const std::string merged =
          f.regions.empty() ? std::string()
                            : ", " + std::to_string(f.regions.size()) + " chunks merged per " +
                                  std::to_string(f.regions.front().bricks) + "^3 bricks";
      std::printf("    level %d: %llu triangles, %.2f MB, error <= %.3f dx%s\n", l,
                  (unsigned long long)lt, double(lb) / 1e6, err, merged.c_str());
    }
    if (!f.points.empty()) {
      uint64_t points = 0, pbytes = 0;
      for (const ChunkRecord& c : f.points) {
        points += c.vertices;
        pbytes += c.bytes;
      }
      std::printf("    spray: %llu points in %zu point chunks, %.3f MB\n",
                  (unsigned long long)points, f.points.size(), double(pbytes) / 1e6);
    }
    for (const AttributeQuantization& a : f.attributes) {
      std::string origin;
      for (int c = 0; c < a.components; ++c)
        origin += (c ? ", " : "") + std::to_string(a.origin[c]);
      std::printf("    attribute %s: %d component(s), origin (%s) range %g, %d bits, step %g\n",
                  a.name.c_str(), a.components, origin.c_str(), double(a.range), a.bits,
                  double(a.step()));
    }
  }
  return 0;
}

}  // namespace

int run_main(int argc, char** argv) {
  CLI::App app{"surfstream: particles to smooth, watertight, streamed triangle mesh caches"};
  app.require_subcommand(1);

  ReconstructOptions ro;
  std::string frames, clip, domain, anchor, memory_limit;
  double smoothing_length = 0;
  auto* rec = app.add_subcommand("reconstruct", "reconstruct surfaces into a Draco chunk cache");
  add_reconstruct_options(rec, ro, frames, clip, domain, anchor, smoothing_length, memory_limit,
                          true);

  std::string export_dir, export_out;
  int64_t export_frame = -1;
  bool export_all = false;
  auto* exp = app.add_subcommand(
      "export", "decode a frame, weld the seams, write .ply/.obj/.usda/.usdz; or .glb with the Draco "
      "chunks");
  exp->add_option("OUTDIR", export_dir, "cache directory")->required();
  auto* exp_frame = exp->add_option("--frame", export_frame, "frame index (default: the first)");
  exp->add_option("-o,--output", export_out,
                  "output mesh file (.ply, .obj, .glb, .usda or .usdz); with --all-frames a {} "
                  "frame pattern (frame_{}.glb), a directory or one .usda stage")
      ->required();
  exp->add_flag("--all-frames", export_all,
                "export every frame, one file each (one time-sampled stage for a .usda)")
      ->excludes(exp_frame);
  int export_lod = 0;
  exp->add_option("--lod", export_lod, "level of detail to export (reconstruct --lod; 0 = full)");

  std::string verify_dir;
  auto* ver = app.add_subcommand(
      "verify", "check every chunk (checksum, decode, counts, bounds) and every seam");
  ver->add_option("OUTDIR", verify_dir, "cache directory")->required();

  std::string merge_dir;
  auto* mrg = app.add_subcommand("merge", "compose manifest.json from --shard fragments");
  mrg->add_option("OUTDIR", merge_dir, "cache directory")->required();

  std::string info_dir;
  auto* inf = app.add_subcommand("info", "describe a cache");
  inf->add_option("OUTDIR", info_dir, "cache directory")->required();

  ReconstructOptions demo;
  demo.input = "scene:dambreak:300000";
  demo.outdir = "demo_out";
  demo.particle_radius = 0.01;
  demo.overwrite = true;
  demo.normals = "area";  // stored, seam-consistent normals: the player shades it smooth
  auto* dem = app.add_subcommand("demo", "reconstruct the built-in dam-break scene (no input)");
  dem->add_option("-o,--output", demo.outdir, "output cache directory (default demo_out)");
  dem->add_option("--scene", demo.input, "scene (default scene:dambreak:300000)");
  dem->add_option("--merged", demo.merged, "also write the welded mesh (.ply/.obj)");
  dem->add_option("--stats-json", demo.stats_json, "write stats JSON");
  dem->add_option("--threads", demo.threads, "worker threads (0 = all cores)");
  dem->add_flag("--quiet,-q", demo.quiet, "no progress or summary output");
  int64_t demo_frames = 1;
  dem->add_option("--frames", demo_frames,
                  "animate N frames at 24 fps (scene frame=0..N-1; default scene then "
                  "scene:dambreak:100000) to play with `surfstream serve` (1)")
      ->check(CLI::Range(int64_t(1), int64_t(10000)));

  ServeCommand serve;
  add_serve_command(app, serve);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help
    // A malformed command line: one line, exit 2.
    std::string what = e.what();
    std::replace(what.begin(), what.end(), '\n', ' ');
    std::fprintf(stderr, "surfstream: usage: %s (see surfstream --help)\n", what.c_str());
    return 2;
  }
  try {
    if (rec->parsed()) {
      finish_options(ro, frames, clip, domain, anchor, smoothing_length, memory_limit);
      return run_and_report(ro);
    }
    if (dem->parsed()) {
      if (demo_frames > 1) {  // one static frame (the default) keeps the input name and bytes
        if (dem->count("--scene") == 0) demo.input = "scene:dambreak:100000";
        demo.input += ":frame={}";
        demo.frames = FrameRange{0, demo_frames - 1, 1};
        demo.fps = 24;
      }
      const int rc = run_and_report(demo);
      if (!demo.quiet)
        std::printf("surfstream demo: watch it: surfstream serve %s  (then open the printed URL)\n",
                    demo.outdir.string().c_str());
      return rc;
    }
    if (serve.app->parsed()) return run_serve(serve);
    if (exp->parsed()) {
      if (export_all) {
        for (const auto& p : export_all_frames(export_dir, export_out, export_lod))
          std::printf("surfstream export: %s\n", p.string().c_str());
        return 0;
      }
      export_mesh(export_dir, export_frame, export_out, export_lod);
      return 0;
    }
    if (inf->parsed()) return info(info_dir);
    if (mrg->parsed()) {
      const MergeReport rep = merge_shards(merge_dir);
      for (const std::string& m : rep.missing) std::printf("surfstream merge: %s\n", m.c_str());
      std::printf("surfstream merge: %zu frame(s) composed%s\n", rep.frames,
                  rep.missing.empty() ? "" : ", some shards missing");
      return rep.missing.empty() ? 0 : 1;
    }
    if (ver->parsed()) {
      VerifyReport rep = verify_cache(verify_dir);
      for (const VerifyFault& f : rep.faults)
        std::printf("FAULT %s: %s\n", f.file.c_str(), f.what.c_str());
      if (rep.lod_chunks)
        std::printf("surfstream verify: %zu level-of-detail chunk checks\n", rep.lod_chunks);
      if (rep.point_chunks)
        std::printf("surfstream verify: %zu spray point chunks, %llu points\n", rep.point_chunks,
                    (unsigned long long)rep.points);
      std::printf("surfstream verify: %zu frame(s), %zu chunks, %zu seams (%zu shared vertices): "
                  "%s\n",
                  rep.frames, rep.chunks, rep.seams_checked, rep.shared_vertices,
                  rep.ok() ? "OK" : (std::to_string(rep.faults.size()) + " fault(s)").c_str());
      return rep.ok() ? 0 : 1;
    }
  } catch (const Interrupted& e) {
    std::fprintf(stderr, "surfstream: %s: %s\n", stage_name(e.stage()), e.what());
    return 128 + e.signal();
  } catch (const Error& e) {
    std::fprintf(stderr, "surfstream: %s: %s\n", stage_name(e.stage()), e.what());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "surfstream: memory: out of memory\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "surfstream: error: %s\n", e.what());
    return 1;
  }
  return 0;
}

int main(int argc, char** argv) {
  mpi_start_if_launched(&argc, &argv);  // only under mpirun with more than one rank
  install_fatal_signal_report();         // a library crashing on an input: one line, exit 1
  const int code = run_main(argc, argv);
  mpi_finish(code);
  return code;
}
