// Loading demonstrations from CSV and MAT-files.
#pragma once

#include <string>

#include "revdmp/demonstration.hpp"

namespace revdmp {

struct DemoLoadOptions {
  /// Sampling rate [Hz] for files without time stamps (CSV without a `t`
  /// column; MAT files without `dt`). 0 = not given: such files are refused
  /// with a message asking for --rate.
  double rate_hz = 0.0;
  /// 0-based index of the demonstration inside a MAT-file with several.
  int index = 0;
};

/// CSV: a header row; a column named `t` (seconds) and every other column a
/// DOF named by its header, or no `t` column and options.rate_hz > 0.
/// Comma-separated; blank lines at the end allowed; '#' comment lines allowed.
/// Throws InputError naming file, line and column on: missing/unreadable file,
/// empty file, ragged rows, non-numeric, NaN or inf values, duplicate or empty
/// column names, non-increasing time, no DOF column.
Demonstration LoadCsv(const std::string& path, const DemoLoadOptions& options = {});

/// MAT-file level 5 (matio): LASA files (`demos` 1xK cell of structs with
/// pos 2xN, t 1xN, vel 2xN; `dt`), robot3d files (`data` Kx1 cell of 6xT:
/// rows 1-3 position [m], rows 4-6 velocity; `dt` optional).
/// DOF names: "x","y"(,"z"). Time: a LASA demonstration's own `t` (it must be
/// strictly increasing; only if it is absent k*dt from its `dt`, the file's
/// `dt` or rate_hz); robot3d k*dt with the file's `dt`, else 1/rate_hz (a `dt`
/// in the file wins over rate_hz). source = "<path>#<index>".
/// Throws InputError naming the file and what is missing or malformed, and the
/// valid index range for a bad index.
Demonstration LoadMat(const std::string& path, const DemoLoadOptions& options = {});

/// Number of demonstrations in a MAT-file (CSV: 1).
int CountDemonstrations(const std::string& path);

/// Dispatches on the extension (.csv / .mat, case-insensitive).
Demonstration LoadDemonstration(const std::string& path, const DemoLoadOptions& options = {});

/// Writes a CSV (header `t,<names>`), atomically: a temporary file in the same
/// directory, then rename. Throws InputError if the directory is not writable.
void WriteTrajectoryCsv(const std::string& path, const std::vector<std::string>& dof_names,
                        const Eigen::VectorXd& t, const Eigen::MatrixXd& y);

/// Atomic write of a text file (temporary file + fsync + rename). On any
/// failure the temporary is removed and an existing target is left as it was.
/// Test hook: with REVDMP_FAULT_ENOSPC_AFTER=N in the environment, the first N
/// calls in the process succeed and every later one fails like a full disk
/// ("write failed: No space left on device").
void WriteFileAtomically(const std::string& path, const std::string& contents);

}  // namespace revdmp
