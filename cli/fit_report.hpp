// The fitting comparison behind analysis/fit_report.md (scripts/fit_report.sh):
//
//   revdmp fit-report FILE... -o fits.csv [--basis 10,20,50]
//                     [--methods lwr,ls,ceres-target,ceres-trajectory]
//                     [--demos all|i,j,...|i-j] [--multi [--no-single]] [--jobs J]
//                     [--rate HZ] [--glitches P] [Ceres fit options]
//
// For every file, every selected demonstration, every N and every method, a
// reversible DMP (default options, --basis N) is fitted to that one
// demonstration and rolled out from its start to its goal with CVODE (BDF,
// rtol 1e-8, atol 1e-10) at its time stamps; with --multi, one model per file
// and N is also fitted to all the selected demonstrations together
// (FitRdmpToDemonstrations; lwr is refused there and skipped) and evaluated
// on each of them at lambda_i = T / T_i from its own start to its own goal.
//
// One CSV row per (file, model, evaluated demonstration, method, N, DOF):
//   file, model ("single" or "multi"), demo (0-based index in the file), method, basis,
//   dof, rmse_pct, max_pct (of the DOF's range in that demonstration),
//   fit_seconds (wall clock of the fit; for a multi model, of the whole fit),
//   converged, iterations, fit_error_pct (the Ceres summary's final RMS error
//   of its own objective; -1 for lwr / ls), status ("ok", or the error that
//   stopped the fit or the rollout, whose metrics are then nan).
//
// Every file is loaded (and its glitch policy applied) before any fit, so a
// bad input is refused before work starts; the CSV is written atomically at
// the end. Fits run in parallel (--jobs), each single-threaded, so the fit
// times are per core (and grow when the machine is shared).
#pragma once

#include "experiment_cli.hpp"

namespace revdmp {

/// Adds `fit-report` to `app`.
void AddFitReportCommand(CLI::App& app, SubcommandHooks* hooks);

}  // namespace revdmp
