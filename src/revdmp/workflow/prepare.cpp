// Preparing a demonstration for learning. See prepare.hpp.
#include "revdmp/workflow/prepare.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "revdmp/error.hpp"
#include "revdmp/orientation.hpp"

namespace revdmp {

std::string ToString(GlitchPolicy v) {
  switch (v) {
    case GlitchPolicy::kError: return "error";
    case GlitchPolicy::kRepair: return "repair";
    case GlitchPolicy::kExclude: return "exclude";
    case GlitchPolicy::kIgnore: return "ignore";
  }
  return "unknown";
}

bool FromString(const std::string& s, GlitchPolicy* v) {
  for (GlitchPolicy p : {GlitchPolicy::kError, GlitchPolicy::kRepair, GlitchPolicy::kExclude, GlitchPolicy::kIgnore}) {
    if (s == ToString(p)) {
      *v = p;
      return true;
    }
  }
  return false;
}

namespace {

// Samples (0-based, first sample after the step) at which a jump occurs.
std::vector<int> JumpSamples(const std::vector<Discontinuity>& jumps) {
  std::vector<int> k;
  for (const auto& j : jumps) k.push_back(j.sample);
  std::sort(k.begin(), k.end());
  k.erase(std::unique(k.begin(), k.end()), k.end());
  return k;
}

double StepNorm(const Demonstration& d, int k) { return (d.y.row(k) - d.y.row(k - 1)).norm(); }

// Re-times each jump as a gap in the recording: the later time stamps are
// shifted so that the step is crossed at the mean speed of the neighbouring
// steps, and the gap is filled with samples at the local spacing, linearly
// interpolated (a regression needs samples wherever it has basis functions).
Demonstration RetimeJumps(const Demonstration& demo, const std::vector<int>& samples, std::vector<std::string>* notes) {
  Demonstration d = demo;
  // Process from the last jump backwards so earlier indices stay valid.
  for (auto it = samples.rbegin(); it != samples.rend(); ++it) {
    const int k = *it;
    if (k < 1 || k >= d.samples()) continue;
    double speed = 0.0, spacing = 0.0;
    int n = 0;
    if (k >= 2) { speed += StepNorm(d, k - 1) / (d.t(k - 1) - d.t(k - 2)); spacing += d.t(k - 1) - d.t(k - 2); ++n; }
    if (k + 1 < d.samples()) { speed += StepNorm(d, k + 1) / (d.t(k + 1) - d.t(k)); spacing += d.t(k + 1) - d.t(k); ++n; }
    if (n == 0 || !(speed > 0.0)) continue;
    speed /= n;
    spacing /= n;
    const double dt_old = d.t(k) - d.t(k - 1);
    const double dt_new = std::max(dt_old, StepNorm(d, k) / speed);
    const int fill = std::max(0, static_cast<int>(std::lround(dt_new / spacing)) - 1);
    const int K = d.samples(), D = d.dofs();
    Demonstration r = d;
    r.t.resize(K + fill);
    r.y.resize(K + fill, D);
    if (d.yd.size()) r.yd.resize(K + fill, D);
    r.t.head(k) = d.t.head(k);
    r.y.topRows(k) = d.y.topRows(k);
    if (d.yd.size()) r.yd.topRows(k) = d.yd.topRows(k);
    for (int i = 1; i <= fill; ++i) {
      const double a = static_cast<double>(i) / (fill + 1);
      r.t(k - 1 + i) = d.t(k - 1) + a * dt_new;
      r.y.row(k - 1 + i) = (1.0 - a) * d.y.row(k - 1) + a * d.y.row(k);
      if (d.yd.size()) r.yd.row(k - 1 + i) = (1.0 - a) * d.yd.row(k - 1) + a * d.yd.row(k);
    }
    r.t.tail(K - k) = d.t.tail(K - k).array() + (dt_new - dt_old);
    r.y.bottomRows(K - k) = d.y.bottomRows(K - k);
    if (d.yd.size()) r.yd.bottomRows(K - k) = d.yd.bottomRows(K - k);
    d = std::move(r);
    char buf[240];
    std::snprintf(buf, sizeof buf,
                  "re-timed the jump before sample %d (0-based) as a gap of %.4g s (was %.4g s), filled with %d "
                  "interpolated samples",
                  k, dt_new, dt_old, fill);
    notes->push_back(buf);
  }
  return d;
}

// Keeps the longest run of samples without a jump.
Demonstration LongestJumpFreePart(const Demonstration& demo, const std::vector<int>& samples, std::vector<std::string>* notes) {
  std::vector<int> cuts = samples;
  cuts.insert(cuts.begin(), 0);
  cuts.push_back(demo.samples());
  int best = 0;
  for (size_t i = 1; i < cuts.size(); ++i)
    if (cuts[i] - cuts[i - 1] > cuts[best + 1] - cuts[best]) best = static_cast<int>(i - 1);
  const int a = cuts[static_cast<size_t>(best)], b = cuts[static_cast<size_t>(best) + 1];
  Demonstration d = demo;
  d.t = demo.t.segment(a, b - a);
  d.y = demo.y.middleRows(a, b - a);
  if (demo.yd.size()) d.yd = demo.yd.middleRows(a, b - a);
  notes->push_back("excluded samples outside " + std::to_string(a) + ".." + std::to_string(b - 1) +
                   " (0-based): the longest part without a jump");
  return d;
}

}  // namespace

Demonstration ApplyGlitchPolicy(const Demonstration& demo, const PrepareOptions& options,
                                std::vector<std::string>* notes) {
  const std::vector<Glitch> glitches = DetectGlitches(demo, options.glitch_detection);
  const std::vector<Discontinuity> jumps = DetectDiscontinuities(demo, options.glitch_detection);
  if (glitches.empty() && jumps.empty()) return demo;
  switch (options.glitches) {
    case GlitchPolicy::kError: {
      std::string msg = demo.source + ": " + std::to_string(glitches.size() + jumps.size()) +
                        " glitch(es) found (spikes: a sample jumping away and back; jumps: a step that "
                        "carries on, i.e. a gap in the recording):\n";
      size_t shown = 0;
      for (const auto& g : glitches) if (shown++ < 20) msg += "  spike: " + g.ToString() + "\n";
      for (const auto& j : jumps) if (shown++ < 20) msg += "  jump: " + j.ToString() + "\n";
      if (shown > 20) msg += "  ... and " + std::to_string(shown - 20) + " more\n";
      msg += "refusing to fit them; use --glitches repair (interpolate spikes, re-time jumps), "
             "--glitches exclude (drop spikes, keep the longest jump-free part) or --glitches ignore";
      throw InputError(msg);
    }
    case GlitchPolicy::kRepair: {
      for (const auto& g : glitches) notes->push_back("repaired spike: " + g.ToString());
      for (const auto& j : jumps) notes->push_back("jump: " + j.ToString());
      Demonstration d = glitches.empty() ? demo : RepairGlitches(demo, glitches);
      return RetimeJumps(d, JumpSamples(jumps), notes);
    }
    case GlitchPolicy::kExclude: {
      for (const auto& g : glitches) notes->push_back("excluded spike: " + g.ToString());
      for (const auto& j : jumps) notes->push_back("jump: " + j.ToString());
      Demonstration d = glitches.empty() ? demo : ExcludeGlitches(demo, glitches);
      // Exclusion of spikes shifts indices: detect the jumps again on the result.
      const std::vector<Discontinuity> j2 = DetectDiscontinuities(d, options.glitch_detection);
      return j2.empty() ? d : LongestJumpFreePart(d, JumpSamples(j2), notes);
    }
    case GlitchPolicy::kIgnore:
      for (const auto& g : glitches) notes->push_back("ignored spike: " + g.ToString());
      for (const auto& j : jumps) notes->push_back("ignored jump: " + j.ToString());
      return demo;
  }
  return demo;
}

Demonstration PrepareDemonstration(const std::string& path, const PrepareOptions& options,
                                   std::vector<std::string>* notes) {
  // Orientation columns made continuous first: a flip at pi is no glitch (orientation.hpp).
  return ApplyGlitchPolicy(WithContinuousOrientation(LoadDemonstration(path, options.load), notes), options, notes);
}

}  // namespace revdmp
