// The spray stage of one frame. See spray_stage.h.
#include "io/job/spray_stage.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "engine/error.h"
#include "formats/draco_chunk.h"
#include "io/job/signals.h"
#include "io/job/timing.h"

namespace surfstream {

nlohmann::json SprayFrame::stats() const {
  const SprayClassification& c = *classes;
  return {{"spray_particles", c.spray_particles},
          {"points_written", written},
          {"point_chunks", points.size()},
          {"clusters", c.clusters},
          {"spray_clusters", c.spray_clusters},
          {"local_components", c.local_components},
          {"clusters_merged", c.merged},
          {"boundary_particles", c.boundary_particles},
          {"removed_from_surface", filtered ? c.spray_particles : 0},
          {"raw_spray_particles", raw_spray},
          {"hysteresis", hysteresis ? nlohmann::json{{"held_fluid", hysteresis->held_fluid},
                                                     {"held_spray", hysteresis->held_spray},
                                                     {"switched", hysteresis->switched},
                                                     {"loose", hysteresis->loose},
                                                     {"unattached", loose_candidates}}
                                    : nlohmann::json(hysteresis_note.empty()
                                                         ? "off" : hysteresis_note)},
          {"seconds", seconds}};
}

void SprayFrame::add_totals(ReconstructSummary& sum) const {
  sum.spray_particles += classes->spray_particles;
  sum.spray_points_written += written;
  sum.spray_merged += classes->merged;
}

nlohmann::json spray_run_stats(const ReconstructOptions& o, const JobSettings& s,
                               const ReconstructSummary& sum) {
  return {{"mode", o.spray},
          {"min_cluster", s.spray.min_cluster},
          {"link_distance", s.spray.link},
          {"rejoin_link_distance", s.spray.rejoin_link},
          {"spray_particles", sum.spray_particles},
          {"points_written", sum.spray_points_written},
          {"clusters_merged", sum.spray_merged}};
}

SprayFrame run_spray_stage(const JobSettings& s, SpillBins& bins, const Quantization& q,
                           ChunkCacheWriter& cache, int64_t frame, SprayHistory* history,
                           bool ids, const std::vector<bool>* own) {
  const auto t0 = JobClock::now();
  SprayFrame out;
  SpraySettings ss;
  ss.link_distance = s.spray.link;
  ss.min_cluster = s.spray.min_cluster;
  try {
    out.classes = std::make_unique<SprayClassification>(
        classify_spray(bins, ss, [] { return stop_requested(); }));
  } catch (const Error&) {
    if (stop_requested()) interrupted("in the spray stage of frame " + std::to_string(frame));
    throw;
  }
  out.raw_spray = out.classes->spray_particles;
  if (history && ids) {
    // With a previous frame, spray rejoins only attached at L_in: the classes at L_in too.
    std::unique_ptr<SprayClassification> rejoin;
    if (history->valid && s.spray.rejoin_link < s.spray.link) {
      SpraySettings si = ss;
      si.link_distance = s.spray.rejoin_link;
      try {
        rejoin = std::make_unique<SprayClassification>(
            classify_spray(bins, si, [] { return stop_requested(); }));
      } catch (const Error&) {
        if (stop_requested()) interrupted("in the spray stage of frame " + std::to_string(frame));
        throw;
      }
      out.loose_candidates = rejoin->spray_particles;
    }
    out.hysteresis =
        apply_spray_hysteresis(bins, *out.classes, s.spray.hysteresis, *history, rejoin.get(), own);
  } else if (history)
    out.hysteresis_note = "off: the input has no particle ids";
  const SprayClassification& c = *out.classes;
  if (stop_requested()) interrupted("in the spray stage of frame " + std::to_string(frame));

  const Lattice& lat = bins.plan().lattice;
  std::vector<size_t> with_spray;
  for (size_t i = 0; i < c.spray.size(); ++i)
    if (!c.spray[i].empty() && (!own || (*own)[i])) with_spray.push_back(i);
  std::vector<ChunkRecord> recs(with_spray.size());
  tbb::parallel_for(size_t(0), with_spray.size(), [&](size_t w) {
    const size_t i = with_spray[w];
    BinHold hold;
    const ParticleSpan p = bins.bin(i, hold);
    std::vector<uint32_t> idx = c.spray[i];
    auto key = [&](uint32_t k) {
      return ClusterKey{p.z[k], p.y[k], p.x[k], p.id ? p.id[k] : 0};
    };
    std::sort(idx.begin(), idx.end(), [&](uint32_t a, uint32_t b) {
      const ClusterKey ka = key(a), kb = key(b);
      return ka != kb ? ka < kb : a < b;
    });
    PointSet pts;
    pts.positions.reserve(3 * idx.size());
    BBox box;
    for (int a = 0; a < 3; ++a) {
      box[0][a] = INFINITY;
      box[1][a] = -INFINITY;
    }
    for (uint32_t k : idx) {
      const float rel[3] = {p.x[k], p.y[k], p.z[k]};
      for (int a = 0; a < 3; ++a) {
        const float w = float(lat.anchor[a] + double(rel[a]));
        pts.positions.push_back(w);
        box[0][a] = std::min(box[0][a], double(w));
        box[1][a] = std::max(box[1][a], double(w));
      }
      pts.radius.push_back(float(s.particle_radius));
      if (p.vx) {
        pts.velocity.push_back(p.vx[k]);
        pts.velocity.push_back(p.vy[k]);
        pts.velocity.push_back(p.vz[k]);
      }
      if (p.id) pts.id.push_back(p.id[k]);
    }
    const std::vector<uint8_t> drc = encode_draco_points(pts, q);
    recs[w] = cache.write_points(frame, unpack_index3(bins.bin_keys()[i]), drc, pts.size(), box);
  });
  for (const ChunkRecord& r : recs) out.written += r.vertices;
  out.points = std::move(recs);
  if (s.spray.remove) {
    out.filtered = std::make_unique<SprayFilteredSource>(bins, c);
    out.filtered->set_quantity_storage(bins.quantity_storage());
  }
  out.seconds = seconds_since(t0);
  return out;
}

}  // namespace surfstream
