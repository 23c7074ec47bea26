// The main job (for now): learn, reproduce, reverse and generalise on
// demonstration files, printing a table of errors per file and model.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "revdmp/workflow/metrics.hpp"
#include "revdmp/primitive.hpp"

namespace revdmp {

struct ShowcaseOptions {
  std::vector<std::string> paths;  // files or directories
  double csv_rate = 125.0;         // for CSV files without a t column
  double mat_rate = 100.0;         // for MAT-files without dt (robot3d Cshape)
  std::string glitches = "repair";
};

/// Errors of one model on one demonstration (all in % of each DOF's range,
/// the worst DOF).
struct ShowcaseRow {
  std::string file, model;
  double rmse = 0, max = 0;     // reproduction (CVODE)
  double rmse_rk4 = 0;          // reproduction, RK4 at 1 ms
  double retrace = 0;           // forward to T, then lambda = -1: max distance to the forward path
  double back_to_start = 0;     // distance to y0 after the backward run
  double goal_end = 0;          // endpoint error for a goal shifted by 10 % of the range
  std::string failure;          // non-empty if a stage failed (e.g. the naive reversal diverged)
};

/// Measures one primitive on one demonstration.
ShowcaseRow MeasurePrimitive(const Primitive& p, const Demonstration& demo);

/// Runs the showcase; returns 0 if every model was learned and measured.
int RunShowcase(const ShowcaseOptions& options, std::ostream& out);

}  // namespace revdmp
