// Preparing a demonstration for learning. See prepare.hpp.
#include "app/prepare.hpp"

#include "revdmp/error.hpp"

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

Demonstration ApplyGlitchPolicy(const Demonstration& demo, const PrepareOptions& options,
                                std::vector<std::string>* notes) {
  const std::vector<Glitch> glitches = DetectGlitches(demo, options.glitch_detection);
  if (glitches.empty()) return demo;
  switch (options.glitches) {
    case GlitchPolicy::kError: {
      std::string msg = demo.source + ": " + std::to_string(glitches.size()) +
                        " single-sample glitch(es) found (a sample jumping away from and back to its "
                        "neighbours):\n";
      for (size_t i = 0; i < glitches.size() && i < 20; ++i) msg += "  " + glitches[i].ToString() + "\n";
      if (glitches.size() > 20) msg += "  ... and " + std::to_string(glitches.size() - 20) + " more\n";
      msg += "refusing to fit them; use --glitches repair (interpolate), --glitches exclude (drop the "
             "samples) or --glitches ignore";
      throw InputError(msg);
    }
    case GlitchPolicy::kRepair:
      for (const auto& g : glitches) notes->push_back("repaired: " + g.ToString());
      return RepairGlitches(demo, glitches);
    case GlitchPolicy::kExclude:
      for (const auto& g : glitches) notes->push_back("excluded: " + g.ToString());
      return ExcludeGlitches(demo, glitches);
    case GlitchPolicy::kIgnore:
      for (const auto& g : glitches) notes->push_back("ignored: " + g.ToString());
      return demo;
  }
  return demo;
}

Demonstration PrepareDemonstration(const std::string& path, const PrepareOptions& options,
                                   std::vector<std::string>* notes) {
  return ApplyGlitchPolicy(LoadDemonstration(path, options.load), options, notes);
}

}  // namespace revdmp
