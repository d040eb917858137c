// lod_regions.h — reconstruct --lod N --lod-region R: after a frame's bricks are written, each
// region of R×R×R bricks is read back (its level-0 chunks decoded and welded by position),
// simplified as one mesh with only its outer border kept (engine/mesh/mesh_lod.h) and written
// as one chunk per level (region_file_name), measured error to the decoded level 0 in Δx.
// Deterministic (a region depends only on its chunk files: any thread count, brick order,
// in-core or out-of-core); regions run in parallel while their estimated bytes fit `budget`.
// Docs: docs/export.md. Cost: ~7 µs per level-0 triangle (3 levels) plus decoding.
#pragma once
#include <cstdint>
#include <vector>

#include "engine/mesh/mesh_lod.h"
#include "engine/quantization.h"
#include "io/chunk_cache.h"

namespace surfstream {

struct LodRegionSettings {
  int levels = 0;       ///< --lod N
  int bricks = 2;       ///< --lod-region R
  double dx = 1;        ///< lattice cell size
  uint64_t budget = 0;  ///< bytes the regions in flight may take (one region always runs)
};

/// The bounding box of a mesh's positions.
BBox bbox_of_mesh(const BrickMesh& m);

/// Encodes each level (levels[k] is level k + 1) and writes it as a chunk of `frame` at `at`: a
/// brick's (lod_file_name), or with `region` a region's (region_file_name). Their records,
/// errors in Δx (`dx`).
std::vector<LodRecord> write_lod_levels(ChunkCacheWriter& cache, int64_t frame, const Index3& at,
                                        bool region, const std::vector<LodLevel>& levels,
                                        const Quantization& q,
                                        const std::vector<AttributeQuantization>& attributes,
                                        double dx);

/// Estimated peak bytes of one region with these level-0 counts (decoded parts, the welded
/// mesh, the simplifier's and the error measurement's arrays, a level's encoder).
uint64_t lod_region_bytes(uint64_t vertices, uint64_t triangles);

/// The frame's regions (sorted by region) built from `chunks` (its level-0 records, written
/// under cache.outdir()). Error(Stage::settings) when one region's estimate exceeds the budget.
std::vector<RegionRecord> write_lod_regions(ChunkCacheWriter& cache, int64_t frame,
                                            const std::vector<ChunkRecord>& chunks,
                                            const Quantization& q,
                                            const std::vector<AttributeQuantization>& attributes,
                                            const LodRegionSettings& s);

}  // namespace surfstream
