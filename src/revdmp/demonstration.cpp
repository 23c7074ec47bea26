// Implements src/revdmp/demonstration.hpp: validation of demonstrations,
// finite-difference velocities on non-uniform grids, detection / repair /
// exclusion of single-sample glitches, detection of discontinuities (steps
// that do not come back), and time reversal.
//
// Conventions used in messages: sample numbers are 1-based and say so
// ("sample 17 (1-based)"); Glitch::sample itself is a 0-based index.
#include "revdmp/demonstration.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>
#include <stdexcept>

#include "revdmp/error.hpp"

namespace revdmp {
namespace {

/// Shortest round-trip-ish formatting for messages (%.17g is exact but noisy;
/// 10 significant digits are enough to recognise a value in a message).
std::string Num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

std::string SourceOf(const Demonstration& demo) {
  return demo.source.empty() ? std::string("demonstration") : demo.source;
}

std::string DofLabel(const Demonstration& demo, int j) {
  std::string s = "DOF " + std::to_string(j + 1);
  if (j >= 0 && j < static_cast<int>(demo.dof_names.size())) s += " '" + demo.dof_names[j] + "'";
  return s;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  double m = v[mid];
  if (v.size() % 2 == 0) {
    const double lower = *std::max_element(v.begin(), v.begin() + mid);
    m = 0.5 * (m + lower);
  }
  return m;
}

/// Median |y[k+1]-y[k]| of a column, floored so that a DOF that hardly moves
/// (median step 0) still gets a positive scale.
double TypicalStep(const Eigen::Ref<const Eigen::VectorXd>& y) {
  const Eigen::Index n = y.size();
  if (n < 2) return 1e-12;
  std::vector<double> steps(n - 1);
  for (Eigen::Index k = 0; k + 1 < n; ++k) steps[k] = std::abs(y(k + 1) - y(k));
  const double range = y.maxCoeff() - y.minCoeff();
  return std::max(Median(std::move(steps)), 1e-12 * (range + 1.0));
}

/// Linear interpolation / extrapolation through (ta, ya), (tb, yb) at t.
double Line(double ta, double ya, double tb, double yb, double t) {
  return ya + (yb - ya) * (t - ta) / (tb - ta);
}

/// Per-DOF set of glitched samples, checked against the demonstration.
std::vector<std::vector<char>> GlitchMask(const Demonstration& demo,
                                          const std::vector<Glitch>& glitches) {
  const int n = demo.samples();
  const int d = demo.dofs();
  if (demo.y.rows() != n) {
    throw std::invalid_argument(SourceOf(demo) + ": " + std::to_string(n) + " time stamps but " +
                                std::to_string(demo.y.rows()) + " position rows");
  }
  std::vector<std::vector<char>> mask(d, std::vector<char>(n, 0));
  for (const Glitch& g : glitches) {
    if (g.dof < 0 || g.dof >= d || g.sample < 0 || g.sample >= n) {
      throw std::invalid_argument(SourceOf(demo) + ": glitch at DOF index " +
                                  std::to_string(g.dof) + ", sample index " +
                                  std::to_string(g.sample) + " (0-based) is outside the " +
                                  std::to_string(n) + " x " + std::to_string(d) + " demonstration");
    }
    mask[g.dof][g.sample] = 1;
  }
  return mask;
}

/// Replaces the masked entries of column `col` of `m` by linear interpolation
/// in time between the nearest unmasked samples; at the ends (no unmasked
/// sample on one side) by linear extrapolation from the two nearest unmasked
/// samples on the other side, or the nearest value if there is only one.
void RepairColumn(const Eigen::VectorXd& t, Eigen::MatrixXd& m, int col,
                  const std::vector<char>& bad, const std::string& what) {
  const int n = static_cast<int>(t.size());
  std::vector<int> good;
  for (int k = 0; k < n; ++k)
    if (!bad[k]) good.push_back(k);
  if (good.empty())
    throw InputError(what + ": every sample is marked as a glitch; nothing to repair from");
  const Eigen::VectorXd orig = m.col(col);
  for (int k = 0; k < n; ++k) {
    if (!bad[k]) continue;
    // First good sample after k.
    auto it = std::upper_bound(good.begin(), good.end(), k);
    const bool has_right = it != good.end();
    const bool has_left = it != good.begin();
    if (has_left && has_right) {
      const int a = *(it - 1), b = *it;
      m(k, col) = Line(t(a), orig(a), t(b), orig(b), t(k));
    } else if (good.size() == 1) {
      m(k, col) = orig(good[0]);
    } else if (has_right) {  // leading end: extrapolate from the first two good samples
      const int a = good[0], b = good[1];
      m(k, col) = Line(t(a), orig(a), t(b), orig(b), t(k));
    } else {  // trailing end
      const int a = good[good.size() - 2], b = good.back();
      m(k, col) = Line(t(a), orig(a), t(b), orig(b), t(k));
    }
  }
}

}  // namespace

void ValidateDemonstration(const Demonstration& demo, int min_samples) {
  const std::string src = SourceOf(demo);
  const long n = demo.t.size();
  const long d = demo.y.cols();
  if (d < 1) throw InputError(src + ": no degrees of freedom (need at least one DOF column)");
  if (static_cast<long>(demo.dof_names.size()) != d) {
    throw InputError(src + ": " + std::to_string(demo.dof_names.size()) + " DOF names for " +
                     std::to_string(d) + " DOF columns");
  }
  for (long j = 0; j < d; ++j) {
    if (demo.dof_names[j].empty()) {
      throw InputError(src + ": DOF " + std::to_string(j + 1) + " has an empty name");
    }
  }
  if (n < min_samples) {
    throw InputError(src + ": " + std::to_string(n) + " samples; at least " +
                     std::to_string(min_samples) + " are needed");
  }
  if (demo.y.rows() != n) {
    throw InputError(src + ": " + std::to_string(n) + " time stamps but " +
                     std::to_string(demo.y.rows()) + " position rows");
  }
  const bool has_yd = demo.yd.size() != 0 || demo.yd.rows() != 0 || demo.yd.cols() != 0;
  if (has_yd && (demo.yd.rows() != n || demo.yd.cols() != d)) {
    throw InputError(src + ": velocities are " + std::to_string(demo.yd.rows()) + " x " +
                     std::to_string(demo.yd.cols()) + " but positions are " + std::to_string(n) +
                     " x " + std::to_string(d));
  }
  for (long k = 0; k < n; ++k) {
    if (!std::isfinite(demo.t(k))) {
      throw InputError(src + ": time stamp of sample " + std::to_string(k + 1) + " (1-based) is " +
                       Num(demo.t(k)) + " (not finite)");
    }
    if (k > 0 && !(demo.t(k) > demo.t(k - 1))) {
      throw InputError(src + ": time is not strictly increasing: sample " + std::to_string(k + 1) +
                       " (1-based) has t = " + Num(demo.t(k)) + " after t = " + Num(demo.t(k - 1)) +
                       " at sample " + std::to_string(k));
    }
  }
  for (long j = 0; j < d; ++j) {
    for (long k = 0; k < n; ++k) {
      if (!std::isfinite(demo.y(k, j))) {
        throw InputError(src + ": position of " + DofLabel(demo, static_cast<int>(j)) +
                         " at sample " + std::to_string(k + 1) + " (1-based) is " +
                         Num(demo.y(k, j)) + " (not finite)");
      }
      if (has_yd && !std::isfinite(demo.yd(k, j))) {
        throw InputError(src + ": velocity of " + DofLabel(demo, static_cast<int>(j)) +
                         " at sample " + std::to_string(k + 1) + " (1-based) is " +
                         Num(demo.yd(k, j)) + " (not finite)");
      }
    }
  }
}

Eigen::MatrixXd FiniteDifferenceVelocities(const Eigen::VectorXd& t, const Eigen::MatrixXd& y) {
  const Eigen::Index n = t.size();
  if (y.rows() != n) {
    throw std::invalid_argument("FiniteDifferenceVelocities: " + std::to_string(n) +
                                " time stamps but " + std::to_string(y.rows()) + " rows");
  }
  if (n < 2) {
    throw InputError("finite differences need at least 2 samples, got " + std::to_string(n));
  }
  Eigen::MatrixXd v(n, y.cols());
  if (n == 2) {  // only a first-order difference is possible
    v.row(0) = (y.row(1) - y.row(0)) / (t(1) - t(0));
    v.row(1) = v.row(0);
    return v;
  }
  // Derivatives of the Lagrange parabola through three neighbouring samples.
  // With h1 = t[k]-t[k-1], h2 = t[k+1]-t[k]:
  //   centre: y' = -h2/(h1(h1+h2)) y[k-1] + (h2-h1)/(h1 h2) y[k] + h1/(h2(h1+h2)) y[k+1]
  for (Eigen::Index k = 1; k + 1 < n; ++k) {
    const double h1 = t(k) - t(k - 1), h2 = t(k + 1) - t(k);
    const double a = -h2 / (h1 * (h1 + h2));
    const double b = (h2 - h1) / (h1 * h2);
    const double c = h1 / (h2 * (h1 + h2));
    v.row(k) = a * y.row(k - 1) + b * y.row(k) + c * y.row(k + 1);
  }
  {  // first sample, parabola through samples 0, 1, 2
    const double h1 = t(1) - t(0), h2 = t(2) - t(1);
    const double a = -(2.0 * h1 + h2) / (h1 * (h1 + h2));
    const double b = (h1 + h2) / (h1 * h2);
    const double c = -h1 / (h2 * (h1 + h2));
    v.row(0) = a * y.row(0) + b * y.row(1) + c * y.row(2);
  }
  {  // last sample, parabola through samples n-3, n-2, n-1
    const double h1 = t(n - 2) - t(n - 3), h2 = t(n - 1) - t(n - 2);
    const double a = h2 / (h1 * (h1 + h2));
    const double b = -(h1 + h2) / (h1 * h2);
    const double c = (h1 + 2.0 * h2) / (h2 * (h1 + h2));
    v.row(n - 1) = a * y.row(n - 3) + b * y.row(n - 2) + c * y.row(n - 1);
  }
  return v;
}

std::string Glitch::ToString() const {
  std::ostringstream os;
  os << (source.empty() ? std::string("demonstration") : source) << ": glitch in DOF " << (dof + 1);
  if (!dof_name.empty()) os << " '" << dof_name << "'";
  os << " at sample " << (sample + 1) << " (1-based): departs by " << Num(jump) << " = "
     << Num(ratio) << " x the typical step " << Num(typical_step);
  return os.str();
}

std::vector<Glitch> DetectGlitches(const Demonstration& demo, const GlitchOptions& options) {
  ValidateDemonstration(demo, 1);  // non-finite data would break the medians
  std::vector<Glitch> out;
  const int n = demo.samples();
  const int d = demo.dofs();
  if (n < 3) return out;
  const Eigen::VectorXd& t = demo.t;
  for (int j = 0; j < d; ++j) {
    const auto y = demo.y.col(j);
    const double typical = TypicalStep(y);
    auto consider = [&](int k, double predicted, double neighbour_spread) {
      const double dep = std::abs(y(k) - predicted);
      if (!(dep > options.ratio_threshold * typical)) return;
      // The two neighbours must agree with each other: a genuine fast motion
      // moves them apart too, a single bad sample does not.
      if (!(neighbour_spread < 0.25 * dep)) return;
      Glitch g;
      g.source = demo.source;
      g.dof = j;
      g.dof_name = j < static_cast<int>(demo.dof_names.size()) ? demo.dof_names[j] : std::string();
      g.sample = k;
      g.jump = dep;
      g.typical_step = typical;
      g.ratio = dep / typical;
      out.push_back(std::move(g));
    };
    // First sample: extrapolate from samples 1 and 2.
    consider(0, Line(t(1), y(1), t(2), y(2), t(0)), std::abs(y(2) - y(1)));
    for (int k = 1; k + 1 < n; ++k) {
      consider(k, Line(t(k - 1), y(k - 1), t(k + 1), y(k + 1), t(k)),
               std::abs(y(k + 1) - y(k - 1)));
    }
    // Last sample: extrapolate from samples n-3 and n-2.
    consider(n - 1, Line(t(n - 3), y(n - 3), t(n - 2), y(n - 2), t(n - 1)),
             std::abs(y(n - 2) - y(n - 3)));
  }
  std::sort(out.begin(), out.end(), [](const Glitch& a, const Glitch& b) {
    return a.sample != b.sample ? a.sample < b.sample : a.dof < b.dof;
  });
  return out;
}

std::string Discontinuity::ToString() const {
  std::ostringstream os;
  os << (source.empty() ? std::string("demonstration") : source) << ": discontinuity in DOF "
     << (dof + 1);
  if (!dof_name.empty()) os << " '" << dof_name << "'";
  os << " between samples " << sample << " and " << (sample + 1) << " (1-based): steps by "
     << Num(step) << " = " << Num(ratio) << " x the typical step " << Num(typical_step)
     << " and does not come back";
  return os.str();
}

std::vector<Discontinuity> DetectDiscontinuities(const Demonstration& demo,
                                                 const GlitchOptions& options) {
  ValidateDemonstration(demo, 1);
  std::vector<Discontinuity> out;
  const int n = demo.samples();
  if (n < 3) return out;
  for (int j = 0; j < demo.dofs(); ++j) {
    const auto y = demo.y.col(j);
    const double typical = TypicalStep(y);
    for (int k = 1; k < n; ++k) {  // the step from k-1 to k
      const double step = std::abs(y(k) - y(k - 1));
      if (!(step > options.ratio_threshold * typical)) continue;
      const double before = k >= 2 ? std::abs(y(k - 1) - y(k - 2)) : 0.0;
      const double after = k + 1 < n ? std::abs(y(k + 1) - y(k)) : 0.0;
      if (!(before < 0.25 * step && after < 0.25 * step)) continue;
      Discontinuity d;
      d.source = demo.source;
      d.dof = j;
      d.dof_name = j < static_cast<int>(demo.dof_names.size()) ? demo.dof_names[j] : std::string();
      d.sample = k;
      d.step = step;
      d.typical_step = typical;
      d.ratio = step / typical;
      out.push_back(std::move(d));
    }
  }
  std::sort(out.begin(), out.end(), [](const Discontinuity& a, const Discontinuity& b) {
    return a.sample != b.sample ? a.sample < b.sample : a.dof < b.dof;
  });
  return out;
}

Demonstration RepairGlitches(const Demonstration& demo, const std::vector<Glitch>& glitches) {
  Demonstration out = demo;
  if (glitches.empty()) return out;
  const auto mask = GlitchMask(demo, glitches);
  const bool has_yd =
      demo.yd.rows() == demo.samples() && demo.yd.cols() == demo.dofs() && demo.yd.size() > 0;
  for (int j = 0; j < demo.dofs(); ++j) {
    if (std::find(mask[j].begin(), mask[j].end(), 1) == mask[j].end()) continue;
    const std::string what = SourceOf(demo) + ": " + DofLabel(demo, j);
    RepairColumn(demo.t, out.y, j, mask[j], what);
    if (has_yd) RepairColumn(demo.t, out.yd, j, mask[j], what);
  }
  return out;
}

Demonstration ExcludeGlitches(const Demonstration& demo, const std::vector<Glitch>& glitches) {
  if (glitches.empty()) return demo;
  const auto mask = GlitchMask(demo, glitches);
  const int n = demo.samples();
  const bool has_yd = demo.yd.size() > 0;
  if (demo.y.rows() != n || (has_yd && demo.yd.rows() != n)) {
    throw std::invalid_argument(SourceOf(demo) +
                                ": ExcludeGlitches on a demonstration whose "
                                "t, y and yd have different numbers of rows");
  }
  std::vector<int> keep;
  for (int k = 0; k < n; ++k) {
    bool bad = false;
    for (const auto& m : mask) bad = bad || m[k];
    if (!bad) keep.push_back(k);
  }
  Demonstration out;
  out.dof_names = demo.dof_names;
  out.source = demo.source;
  const int m = static_cast<int>(keep.size());
  out.t.resize(m);
  out.y.resize(m, demo.dofs());
  if (has_yd) out.yd.resize(m, demo.yd.cols());
  for (int i = 0; i < m; ++i) {
    out.t(i) = demo.t(keep[i]);
    out.y.row(i) = demo.y.row(keep[i]);
    if (has_yd) out.yd.row(i) = demo.yd.row(keep[i]);
  }
  return out;
}

Demonstration TimeReversed(const Demonstration& demo) {
  Demonstration out;
  out.dof_names = demo.dof_names;
  out.source =
      demo.source.empty() ? std::string("(time-reversed)") : demo.source + " (time-reversed)";
  const Eigen::Index n = demo.t.size();
  out.t.resize(n);
  if (n > 0) {
    const double t0 = demo.t(0), t_end = demo.t(n - 1);
    // t'_k = t_end - t_{n-1-k} + t_0: same start time, same (mirrored) spacing.
    for (Eigen::Index k = 0; k < n; ++k) out.t(k) = t_end - demo.t(n - 1 - k) + t0;
    out.t(0) = t0;  // exact, whatever the rounding of t_end - t_end
    out.t(n - 1) = t_end;
  }
  out.y = demo.y.colwise().reverse();
  if (demo.yd.size() > 0) out.yd = -demo.yd.colwise().reverse();
  return out;
}

}  // namespace revdmp
