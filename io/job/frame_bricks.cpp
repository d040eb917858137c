// The brick stage of one frame. See frame_bricks.h.
#include "io/job/frame_bricks.h"

#include <algorithm>
#include <cmath>
#include <mutex>
#include <unordered_map>

#include "engine/mesh/constrained_smoothing.h"
#include "engine/mesh/mesh_lod.h"
#include "engine/mesh/vertex_attributes.h"
#include "formats/draco_chunk.h"
#include "formats/vdb_field_writer.h"
#include "io/atomic_file.h"
#include "io/job/lod_regions.h"
#include "io/job/timing.h"
#include "io/record_spill_file.h"
#include "io/sequence.h"

namespace surfstream {
namespace {
namespace fs = std::filesystem;
using Clock = JobClock;

/// The brick stage returns free heap pages to the system every this many bricks.
constexpr size_t kTrimEveryBricks = 64;
/// Draco's encoder takes about 4x the raw mesh: chunks over this many triangles, and over what
/// a brick's share of the memory plan covers (BrickMemory::mesh_triangles), are encoded one at
/// a time, so two meshes beyond their share never encode together; below that share each
/// brick's encoder is in its own slot (docs/performance.md, session 15).
constexpr size_t kLargeEncodeTriangles = 16384;
/// Finished bricks (a chunk record each: finish frees mesh and payload) that may wait behind a
/// slow one for their turn to be emitted (PipelineHooks::waiting_bricks), so that one slow
/// brick does not leave the other threads idle.
constexpr size_t kWaitingBricks = 64;

}  // namespace

FrameBricksResult run_frame_bricks(const FrameBricks& c) {
  const ReconstructOptions& o = c.options;
  const JobSettings& s = c.settings;
  const BrickPlan& plan = c.stages.plan();
  const BrickStages& stages = c.stages.stages();
  const FieldMethod& field = c.stages.field();
  SpillBins& bins = *c.input.bins;
  BrickSource& source = c.source ? *c.source : bins;
  const FrameInput& in = c.input;
  const Quantization& q = c.quantization;
  const std::vector<AttributeQuantization>& attr_q = c.attributes;
  const int64_t index = c.index;
  FrameJournal& journal = c.journal;
  FrameBricksResult out(index);
  VertexAttributeSettings va;
  va.velocity = s.attributes.velocity;
  va.density = s.attributes.density;
  va.support = s.support_radius;
  va.fallback_reach = plan.halo.particle_reach;
  // Fallback for a vertex no particle reaches: 0 clamped into the frame's value range.
  for (const AttributeQuantization& a : attr_q)
    for (int c = 0; c < a.components; ++c) {
      const float v =
          std::clamp(0.f, a.origin[c], in.attr_hi[a.name == kVelocityAttribute ? c : 3]);
      if (a.name == kVelocityAttribute)
        va.velocity_fallback[c] = v;
      else
        va.density_fallback = v;
    }
  std::vector<bool> skip(bins.bricks().size(), false);
  if (c.owned)
    for (size_t i = 0; i < skip.size(); ++i) skip[i] = !(*c.owned)[i];  // another shard's
  // Every brick adds one chunk record or one empty-brick entry. While the bricks run, chunks
  // are packed records (FrameChunkRecords: at 100M particles 8k records, ~0.45 MB) and
  // empty bricks are one flag per brick (40k bricks at 100M would be ~1 MB of Index3; most
  // bricks of a large frame are empty or interior, so nothing is reserved per brick); both go
  // into the frame record once the particles are freed.
  FrameChunkRecords& frame_chunks = out.chunks;
  std::vector<bool>& brick_empty = out.brick_empty;
  brick_empty.assign(bins.bricks().size(), false);
  size_t& resumed_bricks = out.resumed_bricks;
  for (size_t i = 0; i < bins.bricks().size(); ++i) {
    auto it = c.done_before.find(pack_index3(bins.bricks()[i]));
    if (it == c.done_before.end()) continue;
    skip[i] = true;
    ++resumed_bricks;
    if (it->second.chunk)
      frame_chunks.add(*it->second.chunk);
    else
      brick_empty[i] = true;
    journal.append(it->second);  // the new journal stays complete for another resume
  }

  auto t_bricks = Clock::now();
  const size_t total = bins.bricks().size();
  size_t done = 0;
  const std::string label = "frame " + std::to_string(index);
  // Encoding and writing run in parallel; records are collected in brick order. A written
  // chunk's record waits here (bounded by the bricks in flight) until emit takes it.
  std::mutex written_mutex;
  std::unordered_map<size_t, ChunkRecord> written;
  PipelineHooks hooks;
  if (s.attributes.velocity ||
      s.attributes.density)  // with mesh smoothing: pass 1, at the raw marching-cubes positions
    hooks.meshed = [&](BrickResult& b, const LatticeParticles& gathered) {
      if (!b.mesh.empty()) interpolate_vertex_attributes(plan.lattice, gathered, va, b.mesh);
    };
  std::mutex large_encode;
  const size_t large_triangles =
      std::max<size_t>(kLargeEncodeTriangles, size_t(c.memory.brick.mesh_triangles));
  hooks.finish = [&](BrickResult& b) {
    if (b.mesh.empty()) return;
    size_t decoded_vertices = 0;
    {
      std::unique_lock<std::mutex> one_large;
      if (b.mesh.triangle_count() > large_triangles)
        one_large = std::unique_lock<std::mutex>(large_encode);
      b.payload = encode_draco_chunk(b.mesh, q, kDracoMeshEncoder, attr_q, &decoded_vertices);
    }
    ChunkRecord rec = c.cache.write_chunk(index, b.brick, b.payload, decoded_vertices,
                                          b.mesh.triangle_count(), bbox_of_mesh(b.mesh));
    if (s.lod > 0 && s.lod_region <= 1) {  // --lod: the coarser levels, each its own chunk beside level 0
      std::vector<uint8_t>().swap(b.payload);
      std::unique_lock<std::mutex> one_large;
      if (b.mesh.triangle_count() > large_triangles)
        one_large = std::unique_lock<std::mutex>(large_encode);
      const std::vector<LodLevel> levels =
          build_lod_levels(b.mesh, {.levels = s.lod, .dx = plan.lattice.dx});
      rec.lod = write_lod_levels(c.cache, index, b.brick, false, levels, q, attr_q,
                                 plan.lattice.dx);
    }
    {
      std::lock_guard<std::mutex> lock(written_mutex);
      written.emplace(b.index, std::move(rec));
    }
    // The chunk is on disk: its mesh and payload go now, not when the brick's turn to be
    // emitted comes (behind a slow brick, up to in-flight − threads finished bricks wait,
    // often large ones next to each other).
    b.mesh = BrickMesh();
    std::vector<uint8_t>().swap(b.payload);
    c.crash.hit("chunks");
  };
  hooks.waiting_bricks = kWaitingBricks;
  hooks.skip = [&](size_t i) { return bool(skip[i]); };
  if (c.needed) hooks.skip_raw = [&](size_t i) { return !(*c.needed)[i]; };
  if (c.pass_bins)
    hooks.particle_bin = [&](int pass, size_t i) {
      return size_t(pass) < c.pass_bins->size() && (*c.pass_bins)[size_t(pass)][i];
    };
  hooks.reduce_node_reach = c.reduce_node_reach;
  std::unique_ptr<FieldVdbWriter> vdb;
  if (s.field_vdb) {
    FieldVdbSettings vs;
    vs.dx = plan.lattice.dx;
    vs.anchor = plan.lattice.anchor;
    vs.distance_field = field.distance_field();
    vs.iso = field.iso();
    vs.outside_value = field.outside_value();
    vs.method = o.method;
    vs.particle_radius = s.particle_radius;
    vs.memory_budget = c.memory.vdb_reserve;
    vdb = std::make_unique<FieldVdbWriter>(vs);
    hooks.nodes = [&](const Index3&, const BrickNodes& n) { vdb->add(n.box, n.phi, n.owned); };
  }
  hooks.cancelled = [] { return stop_requested(); };
  hooks.emit = [&](BrickResult& b) {
    ++done;
    if (b.triangles == 0) {
      brick_empty[b.index] = true;
      journal.append({b.brick, std::nullopt});
    } else {
      ChunkRecord rec;
      {
        std::lock_guard<std::mutex> lock(written_mutex);
        auto w = written.find(b.index);
        rec = std::move(w->second);
        written.erase(w);
      }
      journal.append({b.brick, rec});
      frame_chunks.add(rec);
    }
    c.crash.hit("journal");
    // Freed gathers, decoded bins and meshes of different sizes, from every thread, leave
    // free pages scattered through the heaps; hand them back now and then so RSS tracks
    // what is allocated (a few ms per call). In core, only once they exceed one brick's
    // budget: every page handed back is faulted in again by the next bricks (dam break 036
    // sph: 21k → 9.6k page faults, −0.1 CPU-s; docs/performance.md).
    if (done % kTrimEveryBricks == 0) {
      const HeapSample h = heap_sample();
      out.heap_high.in_use = std::max(out.heap_high.in_use, h.in_use + h.mmapped);
      out.heap_high.held_free = std::max(out.heap_high.held_free, h.held_free);
      if (c.memory.out_of_core || h.held_free > c.memory.brick.per_brick) trim_heap();
    }
    c.progress.update(label, done, total, uint64_t(double(in.particles) * done / total));
  };
  // With mesh smoothing the same hooks run in pass 2, on the smoothed owned meshes.
  SmoothedRunStats& smoothed = out.smoothed;
  PipelineStats& ps = out.pipeline;
  const FrameMemoryPlan& mem = c.memory;
  const SpillSettings& spill = s.spill;
  if (!needs_mesh_pass(s.mesh_smoothing)) {
    ps = run_bricks(plan, stages, source, mem.in_flight, hooks);
  } else {
    // The raw-mesh store shares the room left after the resident bins with pass 1's bricks
    // in flight; what does not fit spills (compressed) to the work directory.
    const uint64_t taken = bins.resident_bytes() + mem.quantity_budget;
    const uint64_t budget = mem.room > taken ? mem.room - taken : 0;
    const uint64_t pass1 = mem.in_flight * mem.brick.per_brick;
    RecordSpillFile raw_spill(spill.work_dir, bins.bricks().size(), spill.zstd_level,
                              spill.keep_work);
    smoothed = run_bricks_smoothed(plan, stages, source, s.mesh_smoothing, c.stages.count_radius(), q,
                                   mem.in_flight, budget, hooks,
                                   budget > pass1 ? budget - pass1 : 0, &raw_spill, [&] {
                                     c.crash.hit("pass1");  // raw meshes all stored
                                     // Pass 2 gathers only for constrained smoothing:
                                     // else give the particles' pages (and pass 1's freed
                                     // node grids) back before it starts.
                                     if (constrained_smoothing(s.mesh_smoothing))
                                       source.release_quantities();
                                     else
                                       bins.release_particles();
                                     trim_heap();
                                   });
    ps = smoothed.pipeline;
  }
  out.bricks_s = seconds_since(t_bricks);
  if (ps.cancelled || stop_requested())
    interrupted("in frame " + std::to_string(index) + " after " +
                std::to_string(ps.bricks + resumed_bricks) + " of " + std::to_string(total) +
                " bricks");

  // Stage: the field grid, after the frame's chunks and before the frame is marked complete
  // (a failure leaves no complete frame).
  auto t_vdb = Clock::now();
  if (vdb) {
    const std::string path =
        is_frame_pattern(o.field_vdb) ? expand_frame_pattern(o.field_vdb, index) : o.field_vdb;
    write_file_atomic_by_name(path, [&](const fs::path& tmp) { vdb->write(tmp.string()); });
    out.vdb_stats = {{"path", path},
                     {"active_voxels", vdb->active_voxels()},
                     {"grid_bytes", vdb->memory_bytes()},
                     {"grid_mem_usage_bytes", vdb->vdb_mem_usage()},
                     {"reserved_bytes", mem.vdb_reserve},
                     {"band_width", vdb->band_width()},
                     {"seconds", seconds_since(t_vdb)}};
    vdb.reset();
  }
  return out;
}

}  // namespace surfstream
