// Model files: versioned JSON.
//
//   { "format": "revdmp-model", "version": 1, "kind": "rdmp" | "dmp",
//     "dof_names": [...], "duration": T, "options": {...}, "basis": {"centres":
//     [...], "widths": [...]}, "dofs": [{"y0","g","range","amplitude","scaled"}],
//     "weights_fwd": [[...]...], "weights_rev": ..., "learn_info": {...},
//     "fit": {...} }
//
// "fit" (optional; FitInfo, solvers/revdmp/solvers/ceres_fit.hpp) records how the
// parameters were fitted: {"method": "ls" | "lwr" | "ceres-target" |
// "ceres-trajectory", and for a Ceres fit "start", "objective",
// "free_parameters", "demonstrations", "converged", "termination",
// "message", "iterations", "initial_cost", "final_cost",
// "initial_error_pct", "final_error_pct", "time_seconds", "stages": [{"name",
// "termination", "iterations", "initial_cost", "final_cost",
// "time_seconds"}]}. Absent in files written before it existed (or by
// LearnRdmp/LearnDmp directly): they load unchanged; only "method" is
// required when it is present.
//
// Loading checks every field and names the first problem ("model.json: field
// 'basis.widths' has 49 values; expected 50"). A different format version is
// refused with both versions named.
#pragma once

#include <string>

#include "revdmp/primitive.hpp"

namespace revdmp {

constexpr int kModelFormatVersion = 1;

std::string ModelToJson(const Primitive& p);
/// `origin` names the source in error messages.
Primitive ModelFromJson(const std::string& text, const std::string& origin);

void SaveModel(const std::string& path, const Primitive& p);  // atomic
Primitive LoadModel(const std::string& path);

}  // namespace revdmp
