// Preparing a demonstration for learning: loading, then the glitch policy
// (docs/cli.md §2).
#pragma once

#include <string>
#include <vector>

#include "revdmp/io/demo_io.hpp"
#include "revdmp/demonstration.hpp"

namespace revdmp {

/// What to do with glitches found in a demonstration. Two kinds are detected:
/// spikes (one sample jumps away from its neighbours and back) and jumps (the
/// position steps by far more than the typical step between two samples and
/// carries on from there: a gap in the recording, as in the robot3d files).
///  kError   (default) refuse, listing every glitch (source, DOF, sample, size)
///  kRepair  spikes: replace the sample by interpolation of its neighbours;
///           jumps: re-time the gap, i.e. shift the later time stamps so the
///           step is crossed at the local speed (samples were lost, time passed)
///  kExclude spikes: drop the sample; jumps: keep the longest jump-free part
///  kIgnore  learn from the data as it is (the glitches are still reported)
enum class GlitchPolicy { kError, kRepair, kExclude, kIgnore };
std::string ToString(GlitchPolicy v);
bool FromString(const std::string& s, GlitchPolicy* v);

struct PrepareOptions {
  DemoLoadOptions load;
  GlitchPolicy glitches = GlitchPolicy::kError;
  GlitchOptions glitch_detection;
};

/// Loads and applies the glitch policy. `notes` receives one line per
/// glitch handled. Throws InputError (kError: listing the glitches and the
/// --glitches options).
Demonstration PrepareDemonstration(const std::string& path, const PrepareOptions& options,
                                   std::vector<std::string>* notes);

/// Applies the glitch policy to a loaded demonstration.
Demonstration ApplyGlitchPolicy(const Demonstration& demo, const PrepareOptions& options,
                                std::vector<std::string>* notes);

}  // namespace revdmp
