// Gain tuning program. See gain_problem.hpp for the equations.
#include "revdmp/solvers/gain_problem.hpp"

#include <ceres/jet.h>

#include "revdmp/basis.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>

namespace ceres {

// expm1 at -inf for the Jet of this program, found by argument-dependent lookup
// in the kernel (more specialised than ceres' template, so it wins). The
// kernel's gating (20) computes q = 1 - (1 - w)^m as -expm1(m log1p(-w)); at
// the phase's midpoint z = 0 (|s| < ~1e-8, which the symmetric sample grids hit
// exactly at the default gains) w rounds to 1, log1p(-1) = -inf and ceres'
// derivative rule exp(-inf) * (+-inf) gives NaN. The exact derivative there is
// d/dw [1 - (1 - w)^m] = m (1 - w)^(m - 1) = 0 (m > 1) and d/dm = 0: this overload
// returns expm1(-inf) = -1 with a zero derivative, and is ceres' rule otherwise.
template <int S>
inline Jet<double, S> expm1(const Jet<double, S>& f) {
  using J = Jet<double, S>;
  if (f.a == -std::numeric_limits<double>::infinity()) return J(-1.0);
  const double e = std::expm1(f.a);
  return J(e, (e + 1.0) * f.v);
}

// The normalised Gaussian basis (basis.hpp) for the program's Jet, found by
// argument-dependent lookup in the kernel like expm1 above. The same formula
// as the template, but the kernels whose exponent exceeds the smallest by more
// than kNegligibleExponent are 0 with a zero derivative, as in the double
// path (basis.cpp): their values (< e^-40 of the largest) and derivatives are
// below the rounding of the sum, and their exponentials were most of the cost
// (libm's underflow path). The subtracted minimum is a constant: it cancels
// in the normalisation.
template <int S>
inline void NormalisedGaussianWeights(const Jet<double, S>* c, const Jet<double, S>* h, int N, const Jet<double, S>& q,
                                      Jet<double, S>* phi) {
  using J = Jet<double, S>;
  double emin = std::numeric_limits<double>::infinity();
  for (int i = 0; i < N; ++i) {
    const double d = q.a - c[i].a;
    emin = std::min(emin, h[i].a * d * d);
  }
  J sum(0.0);
  int first = N, last = -1;  // the kernels kept
  for (int i = 0; i < N; ++i) {
    const double d0 = q.a - c[i].a;
    if (h[i].a * d0 * d0 - emin > revdmp::kNegligibleExponent) {
      phi[i] = J(0.0);
      continue;
    }
    const J d = q - c[i];
    phi[i] = exp(J(emin) - h[i] * d * d);
    sum += phi[i];
    first = std::min(first, i);
    last = i;
  }
  // The zeros stay exactly 0 (a Jet times 0 would be 0 as well): normalise the kept ones only.
  const J inv = J(1.0) / sum;
  for (int i = first; i <= last; ++i) phi[i] *= inv;
}

}  // namespace ceres

#include "revdmp/error.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/rdmp_kernel.hpp"
#include "revdmp/rdmp_trajectory.hpp"

namespace revdmp::tuning {


std::string ToString(Gain g) {
  switch (g) {
    case Gain::kAlphaZ: return "alpha_z";
    case Gain::kGatingM: return "m";
    case Gain::kAlphaY: return "alpha_y";
    case Gain::kEpsilon: return "epsilon";
    case Gain::kTimeScale: return "lambda";
  }
  return "unknown";
}

bool FromString(const std::string& s, Gain* g) {
  static const std::pair<const char*, Gain> kNames[] = {
      {"alpha_z", Gain::kAlphaZ}, {"m", Gain::kGatingM},       {"gating_m", Gain::kGatingM},
      {"alpha_y", Gain::kAlphaY}, {"epsilon", Gain::kEpsilon}, {"eps", Gain::kEpsilon},
      {"lambda", Gain::kTimeScale}, {"time_scale", Gain::kTimeScale}};
  for (const auto& [name, v] : kNames) {
    if (s == name) {
      *g = v;
      return true;
    }
  }
  return false;
}

std::vector<Gain> ParseGainList(const std::string& text) {
  std::vector<Gain> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    Gain g;
    if (!FromString(item, &g)) {
      throw InputError("unknown gain '" + item + "' (valid: alpha_z, m, alpha_y, epsilon, lambda)");
    }
    if (std::find(out.begin(), out.end(), g) != out.end()) throw InputError("gain '" + item + "' given twice");
    out.push_back(g);
  }
  if (out.empty()) throw InputError("no gain given (valid: alpha_z, m, alpha_y, epsilon, lambda)");
  return out;
}

std::string GainValues::ToString() const {
  std::ostringstream os;
  os.precision(6);
  for (int i = 0; i < kNumGains; ++i) {
    os << (i ? ", " : "") << tuning::ToString(static_cast<Gain>(i)) << " = " << v[static_cast<size_t>(i)];
  }
  return os.str();
}

std::string ToString(SolverStatus s) {
  switch (s) {
    case SolverStatus::kConverged: return "converged";
    case SolverStatus::kAcceptable: return "acceptable";
    case SolverStatus::kInfeasible: return "infeasible";
    case SolverStatus::kIterationLimit: return "iteration-limit";
    case SolverStatus::kTimeLimit: return "time-limit";
    case SolverStatus::kFailure: return "failure";
  }
  return "unknown";
}

namespace {

template <typename T>
bool Violated(std::string* error, const std::string& name, T value, const char* constraint) {
  if (error) {
    std::ostringstream os;
    os << name << " = " << value << ". Violated constraint: " << constraint;
    *error = os.str();
  }
  return false;
}

double Value(double x) { return x; }
template <int S>
double Value(const ceres::Jet<double, S>& x) { return x.a; }

// atanh(1 - epsilon); ceres::Jet has no atanh: d/de atanh(1 - e) = -1 / (e (2 - e)).
double PhaseEnd(double eps) { return std::atanh(1.0 - eps); }
template <int S>
ceres::Jet<double, S> PhaseEnd(const ceres::Jet<double, S>& eps) {
  ceres::Jet<double, S> r;
  r.a = std::atanh(1.0 - eps.a);
  r.v = eps.v * (-1.0 / (eps.a * (2.0 - eps.a)));
  return r;
}

std::string DofList(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ", ") + n;
  return s;
}

// The basis values Phi (K x N) as the banded rows learning uses (each row
// from its first to its last non-zero kernel, BandedRows::FromDense, as
// FitWeights builds them): formed once per evaluation and shared by every DOF
// and direction.
template <typename T>
BandedRows PhiRows(const std::vector<T>& phi, int K, int N) {
  Eigen::MatrixXd P(K, N);
  for (int k = 0; k < K; ++k)
    for (int i = 0; i < N; ++i) P(k, i) = Value(phi[static_cast<size_t>(k) * N + i]);
  return BandedRows::FromDense(P);
}

// Weighted regularised least squares of learning.hpp (FitWeights(Phi, mult,
// target), which is SharedPhaseRegression on these rows with amplitude 1),
// for the scalar types of the program. `mult`, `target`: K.
Eigen::VectorXd FitLsValue(const BandedRows& rows, const Eigen::VectorXd& mult, const Eigen::VectorXd& target,
                           const RegressionOptions& reg, const std::string& what) {
  return SharedPhaseRegression(rows, mult, reg, what).Fit(1.0, target, what);
}

void FitLs(const BandedRows& rows, const std::vector<double>&, const std::vector<double>& mult,
           const std::vector<double>& target, const RegressionOptions& reg, const std::string& what, double* w) {
  const int K = rows.rows();
  const Eigen::VectorXd sol = FitLsValue(rows, Eigen::Map<const Eigen::VectorXd>(mult.data(), K),
                                         Eigen::Map<const Eigen::VectorXd>(target.data(), K), reg, what);
  for (int i = 0; i < rows.cols; ++i) w[i] = sol(i);
}

// Jet version: the value as above; the derivative by implicit
// differentiation of the normal equations (A'A + rho I) w = A'b, rho = ridge tr(A'A)/N:
//   H dw = dA'(b - A w) + A'(db - dA w) - drho w,   drho = 2 ridge <A, dA> / N.
// Row k of Phi and of its derivative vanish outside the row's window (the
// kernels NormalisedGaussianWeights above did not keep are exactly 0 with a
// zero derivative; the kept ones are >= e^-40 of the largest, so the window
// of the values is that of the derivatives), so H and the right-hand sides
// are sums over the windows, O(K w^2 + K w S) for windows of w columns, and H
// is banded (BandedCholesky, O(N w^2)), instead of the O(K N^2 + N^3) of
// dense products.
template <int S>
void FitLs(const BandedRows& rows, const std::vector<ceres::Jet<double, S>>& phi,
           const std::vector<ceres::Jet<double, S>>& mult, const std::vector<ceres::Jet<double, S>>& target,
           const RegressionOptions& reg, const std::string& what, ceres::Jet<double, S>* w) {
  using Jet = ceres::Jet<double, S>;
  const int K = rows.rows(), N = rows.cols;
  Eigen::VectorXd m(K), b(K);
  for (int k = 0; k < K; ++k) {
    m(k) = mult[static_cast<size_t>(k)].a;
    b(k) = target[static_cast<size_t>(k)].a;
  }
  const Eigen::VectorXd w0 = FitLsValue(rows, m, b, reg, what);
  for (int i = 0; i < N; ++i) w[i] = Jet(w0(i));
  // H = A'A on the windows (lower triangle), A = diag(m) Phi.
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(N, N);
  int bandwidth = 0;
  for (int k = 0; k < K; ++k) {
    const int lo = rows.lo[static_cast<size_t>(k)], wk = rows.width(k);
    bandwidth = std::max(bandwidth, wk - 1);
    const double m2 = m(k) * m(k);
    if (m2 == 0.0) continue;
    const double* r = rows.row(k);
    for (int i = 0; i < wk; ++i) {
      const double ri = m2 * r[i];
      for (int c = 0; c <= i; ++c) H(lo + i, lo + c) += ri * r[c];
    }
  }
  const double mean_diag = H.trace() / static_cast<double>(N);
  if (!(mean_diag > 0.0)) return;  // FitLsValue returned 0: locally constant
  const double ridge = std::max(reg.ridge, 0.0);
  H.diagonal().array() += ridge * mean_diag + 1e-300;
  BandedCholesky chol;
  if (!chol.Factorize(H, bandwidth)) throw NumericalError(what + ": normal matrix singular in the derivative");
  // Right-hand sides, row-major N x S: one column per derivative direction q.
  std::vector<double> rhs(static_cast<size_t>(N) * S, 0.0);  // rhs[i * S + q]
  std::array<double, S> drho{};
  std::array<bool, S> any{};
  for (int k = 0; k < K; ++k) {
    const int lo = rows.lo[static_cast<size_t>(k)], wk = rows.width(k);
    const double* r = rows.row(k);
    const Jet* row = phi.data() + static_cast<size_t>(k) * N + lo;
    const Jet& mk = mult[static_cast<size_t>(k)];
    const Jet& bk = target[static_cast<size_t>(k)];
    double aw = 0.0;  // (A w0)_k
    for (int i = 0; i < wk; ++i) aw += r[i] * w0(lo + i);
    aw *= m(k);
    const double e = b(k) - aw;
    for (int q = 0; q < S; ++q) {
      const double dm = mk.v[q], db = bk.v[q];
      // dA_ki = dm P_ki + m dP_ki; (dA w0)_k and <A_k, dA_k>.
      double dAw = 0.0, adA = 0.0;
      bool nonzero = dm != 0.0 || db != 0.0;
      for (int i = 0; i < wk; ++i) {
        const double dA = dm * r[i] + m(k) * row[i].v[q];
        dAw += dA * w0(lo + i);
        adA += m(k) * r[i] * dA;
        nonzero = nonzero || dA != 0.0;
      }
      any[static_cast<size_t>(q)] = any[static_cast<size_t>(q)] || nonzero;
      drho[static_cast<size_t>(q)] += adA;
      const double t = m(k) * (db - dAw);
      for (int i = 0; i < wk; ++i)
        rhs[static_cast<size_t>(lo + i) * S + q] += (dm * r[i] + m(k) * row[i].v[q]) * e + r[i] * t;
    }
  }
  for (int q = 0; q < S; ++q) {
    if (!any[static_cast<size_t>(q)]) continue;
    const double d = 2.0 * ridge * drho[static_cast<size_t>(q)] / N;
    for (int i = 0; i < N; ++i) rhs[static_cast<size_t>(i) * S + q] -= d * w0(i);
  }
  chol.Solve(rhs.data(), S, S);
  for (int q = 0; q < S; ++q) {
    if (!any[static_cast<size_t>(q)]) continue;
    for (int i = 0; i < N; ++i) w[i].v[q] = rhs[static_cast<size_t>(i) * S + q];
  }
}

}  // namespace

bool GainProblemOptions::IsValid(std::string* error) const {
  std::set<Gain> seen;
  for (Gain g : free) {
    if (!seen.insert(g).second) return Violated(error, "free gain " + ToString(g), "twice", "each gain at most once");
  }
  for (int i = 0; i < kNumGains; ++i) {
    const GainBound& b = bounds[static_cast<size_t>(i)];
    const std::string name = "bounds of " + ToString(static_cast<Gain>(i));
    if (b.lower == 0.0 && b.upper == 0.0) continue;
    if (!(b.lower > 0.0) || !std::isfinite(b.lower) || !std::isfinite(b.upper) || !(b.upper >= b.lower)) {
      std::ostringstream os;
      os << "[" << b.lower << ", " << b.upper << "]";
      return Violated(error, name, os.str(), "0 < lower <= upper < inf");
    }
    if (static_cast<Gain>(i) == Gain::kEpsilon && !(b.upper < 1.0))
      return Violated(error, "upper bound of epsilon", b.upper, "epsilon < 1");
  }
  if (v_max.size() == 0) return Violated(error, "v_max", "empty", "a velocity limit per DOF");
  for (Eigen::Index j = 0; j < v_max.size(); ++j) {
    if (!(v_max(j) > 0.0) || !std::isfinite(v_max(j)))
      return Violated(error, "v_max[" + std::to_string(j) + "]", v_max(j), "0 < v_max < inf");
  }
  for (Eigen::Index j = 0; j < a_max.size(); ++j) {
    if (!(a_max(j) > 0.0) || !std::isfinite(a_max(j)))
      return Violated(error, "a_max[" + std::to_string(j) + "]", a_max(j), "0 < a_max < inf");
  }
  if (!(tail >= 0.0) || !std::isfinite(tail)) return Violated(error, "tail", tail, "tail >= 0");
  if (!(max_step >= 0.0) || !std::isfinite(max_step)) return Violated(error, "max_step", max_step, "max_step >= 0");
  if (!(margin >= 0.0 && margin < 0.5)) return Violated(error, "margin", margin, "0 <= margin < 0.5");
  if (!(reverse_weight >= 0.0) || !std::isfinite(reverse_weight))
    return Violated(error, "reverse_weight", reverse_weight, "reverse_weight >= 0");
  if (!(smoothness_weight >= 0.0) || !std::isfinite(smoothness_weight))
    return Violated(error, "smoothness_weight", smoothness_weight, "smoothness_weight >= 0");
  if (!(duration_weight >= 0.0) || !std::isfinite(duration_weight))
    return Violated(error, "duration_weight", duration_weight, "duration_weight >= 0");
  return true;
}

GainProblem::GainProblem(const Demonstration& demo, const RdmpOptions& base, const GainProblemOptions& options)
    : demo_(demo), base_(base), options_(options) {
  std::string err;
  if (!options_.IsValid(&err)) throw InputError("tuning options: " + err);
  ValidateDemonstration(demo_, 5);
  D_ = demo_.dofs();
  K_ = demo_.samples();
  T_ = demo_.duration();
  const std::string dofs = std::to_string(D_) + " DOF" + (D_ == 1 ? "" : "s") + " (" + DofList(demo_.dof_names) + ")";
  if (options_.v_max.size() != D_) {
    throw InputError("velocity limit v_max has " + std::to_string(options_.v_max.size()) +
                     " values; the demonstration has " + dofs);
  }
  if (options_.a_max.size() != 0 && options_.a_max.size() != D_) {
    throw InputError("acceleration limit a_max has " + std::to_string(options_.a_max.size()) +
                     " values; the demonstration has " + dofs);
  }
  for (size_t i = 0; i < options_.goals.size(); ++i) {
    const Eigen::VectorXd& g = options_.goals[i];
    if (g.size() != D_)
      throw InputError("goal " + std::to_string(i + 1) + " has " + std::to_string(g.size()) + " values; the demonstration has " + dofs);
    if (!g.allFinite()) throw InputError("goal " + std::to_string(i + 1) + " is not finite");
  }
  const bool has_lambda = std::find(options_.free.begin(), options_.free.end(), Gain::kTimeScale) != options_.free.end();
  if (has_lambda && !base_.speed_scales_forcing) {
    throw InputError("a time scale (lambda) needs p = lambda f(z) (option B); it is not an exact time scale with "
                     "--no-speed-scaling");
  }
  if (base_.regression.method != RegressionMethod::kLeastSquares) {
    throw InputError("tuning refits the weights by least squares (--fit ls); LWR is not supported");
  }
  model_ = LearnRdmp(demo_, base_);
  N_ = model_.basis.size();
  auto is_free = [&](Gain g) { return std::find(options_.free.begin(), options_.free.end(), g) != options_.free.end(); };
  const bool phase_end = base_.gating_support == GatingSupport::kPhaseEnd;
  if (phase_end && base_.alpha_z == 0.0 && is_free(Gain::kAlphaZ) && is_free(Gain::kEpsilon)) {
    throw InputError("with the phase-end gating support alpha_z and epsilon are tied, alpha_z = 2 atanh(1 - epsilon) / T "
                     "(the forcing is on exactly over the demonstration): free one of them, or use --gating-support "
                     "asymptotic, or give a starting --alpha-z to decouple them");
  }
  alpha_z_follows_epsilon_ = base_.alpha_z == 0.0 && !is_free(Gain::kAlphaZ);
  epsilon_follows_alpha_z_ = phase_end && base_.alpha_z == 0.0 && is_free(Gain::kAlphaZ);
  margin_ = options_.margin;

  reference_[Gain::kAlphaZ] = model_.options.alpha_z;
  reference_[Gain::kGatingM] = model_.options.gating_m;
  reference_[Gain::kAlphaY] = model_.options.alpha_y;
  reference_[Gain::kEpsilon] = model_.options.epsilon;
  reference_[Gain::kTimeScale] = 1.0;
  std::array<GainBound, kNumGains> def;
  def[0] = {0.5 * reference_[Gain::kAlphaZ], 2.0 * reference_[Gain::kAlphaZ]};
  def[1] = {0.5, 12.0};
  def[2] = {0.1 * reference_[Gain::kAlphaY], 10.0 * reference_[Gain::kAlphaY]};
  def[3] = {1e-4, 0.1};
  def[4] = {0.05, 1.0};
  const int n = num_variables();
  lower_.resize(n);
  upper_.resize(n);
  for (int q = 0; q < n; ++q) {
    const int i = static_cast<int>(options_.free[static_cast<size_t>(q)]);
    GainBound& b = options_.bounds[static_cast<size_t>(i)];
    if (b.lower == 0.0 && b.upper == 0.0) b = def[static_cast<size_t>(i)];
    lower_(q) = std::log(b.lower / reference_.v[static_cast<size_t>(i)]);
    upper_(q) = std::log(b.upper / reference_.v[static_cast<size_t>(i)]);
  }

  std::vector<std::string> notes;
  yd_ = LearningVelocities(demo_, model_.options.velocities, &notes);
  ranges_.resize(D_);
  for (int j = 0; j < D_; ++j) {
    const double r = demo_.y.col(j).maxCoeff() - demo_.y.col(j).minCoeff();
    ranges_(j) = r > 0.0 ? r : 1.0;
  }
  spacing_ = T_ / (K_ - 1);
  max_step_ = options_.max_step > 0.0 ? options_.max_step : spacing_;
  const int n_tail = static_cast<int>(std::lround(options_.tail * T_ / spacing_));
  fwd_times_.resize(static_cast<size_t>(K_));
  rev_times_.resize(static_cast<size_t>(K_));
  rev_index_.resize(static_cast<size_t>(K_));
  for (int k = 0; k < K_; ++k) fwd_times_[static_cast<size_t>(k)] = demo_.t(k) - demo_.t(0);
  fwd_times_.back() = T_;
  for (int i = 0; i < K_; ++i) {
    rev_times_[static_cast<size_t>(i)] = T_ - fwd_times_[static_cast<size_t>(K_ - 1 - i)];
    rev_index_[static_cast<size_t>(i)] = K_ - 1 - i;
  }
  rev_times_.front() = 0.0;
  rev_times_.back() = T_;
  for (int i = 1; i <= n_tail; ++i) {
    fwd_times_.push_back(T_ + i * spacing_);
    rev_times_.push_back(T_ + i * spacing_);
  }

  // The program's refit must be LearnRdmp's: compare at the reference gains.
  {
    Eigen::MatrixXd wf, wr;
    RefitWeights(ToU(reference_), &wf, &wr);
    const double scale = std::max(1.0, std::max(model_.w_fwd.cwiseAbs().maxCoeff(), model_.w_rev.cwiseAbs().maxCoeff()));
    const double diff = std::max((wf - model_.w_fwd).cwiseAbs().maxCoeff(), (wr - model_.w_rev).cwiseAbs().maxCoeff());
    if (!(diff <= 1e-8 * scale)) {
      throw std::logic_error("gain tuning: the program's least-squares refit differs from LearnRdmp's by " +
                             std::to_string(diff) + " (weights up to " + std::to_string(scale) +
                             "): gain_problem.cpp is out of step with rdmp.cpp");
    }
  }
  const int per_sample = options_.a_max.size() ? 2 * D_ : D_;
  auto add_run = [&](const std::string& name, int goal, bool reverse) {
    RunInfo r;
    r.name = name;
    r.goal = goal;
    r.reverse = reverse;
    r.first_constraint = num_constraints_;
    r.samples = static_cast<int>(reverse ? rev_times_.size() : fwd_times_.size());
    num_constraints_ += r.samples * per_sample;
    runs_.push_back(r);
  };
  for (int g = -1; g < static_cast<int>(options_.goals.size()); ++g) {
    const std::string suffix = g < 0 ? "" : " (goal " + std::to_string(g + 1) + ")";
    add_run("forward" + suffix, g, false);
    if (options_.reverse) add_run("reverse" + suffix, g, true);
  }
  SelectAllConstraints();
}

void GainProblem::SelectConstraints(std::vector<int> indices) {
  std::sort(indices.begin(), indices.end());
  indices.erase(std::unique(indices.begin(), indices.end()), indices.end());
  if (!indices.empty() && (indices.front() < 0 || indices.back() >= num_constraints_))
    throw std::out_of_range("SelectConstraints: index outside 0.." + std::to_string(num_constraints_ - 1));
  selection_ = std::move(indices);
}

void GainProblem::SelectAllConstraints() {
  selection_.resize(static_cast<size_t>(num_constraints_));
  for (int i = 0; i < num_constraints_; ++i) selection_[static_cast<size_t>(i)] = i;
}

void GainProblem::SetMargin(double margin) {
  if (!(margin >= 0.0 && margin < 0.5)) throw InputError("margin = " + std::to_string(margin) + ". Violated constraint: 0 <= margin < 0.5");
  margin_ = margin;
}

GainValues GainProblem::Gains(const Eigen::VectorXd& u) const {
  if (u.size() != num_variables())
    throw InputError("gain vector has " + std::to_string(u.size()) + " values; expected " + std::to_string(num_variables()));
  GainValues g = reference_;
  for (int q = 0; q < num_variables(); ++q) {
    const Gain gi = options_.free[static_cast<size_t>(q)];
    g[gi] = reference_[gi] * std::exp(u(q));
  }
  if (epsilon_follows_alpha_z_) {
    // 1 - tanh(x) without cancellation, x = alpha_z T / 2.
    const double e2 = std::exp(-g[Gain::kAlphaZ] * T_);
    g[Gain::kEpsilon] = 2.0 * e2 / (1.0 + e2);
  }
  if (alpha_z_follows_epsilon_) g[Gain::kAlphaZ] = 2.0 * PhaseEnd(g[Gain::kEpsilon]) / T_;
  return g;
}

Eigen::VectorXd GainProblem::ToU(const GainValues& g) const {
  Eigen::VectorXd u(num_variables());
  for (int q = 0; q < num_variables(); ++q) {
    const Gain gi = options_.free[static_cast<size_t>(q)];
    u(q) = std::log(g[gi] / reference_[gi]);
  }
  return u;
}

Eigen::VectorXd GainProblem::InitialPoint() const {
  return Eigen::VectorXd::Zero(num_variables()).cwiseMax(lower_).cwiseMin(upper_);
}

// The program for scalar T. `gains`: all five (free ones carry derivatives).
template <typename T>
void GainProblem::EvaluateT(const std::array<T, kNumGains>& gains, T* objective, T* constraints,
                            T* rmse2, std::vector<T>* weights_out) const {
  using std::tanh;
  const int D = D_, N = N_, K = K_;
  // Phase end s_end = atanh(1 - epsilon); with the phase-end support and
  // alpha_z free, epsilon follows alpha_z (s_end = alpha_z T / 2).
  const T s_end = epsilon_follows_alpha_z_ ? gains[0] * (0.5 * T_) : PhaseEnd(gains[3]);
  const T alpha_z = alpha_z_follows_epsilon_ ? T(2.0) * s_end / T_ : gains[0];
  const T m = gains[1], alpha_y = gains[2], lambda = gains[4];
  const T s0 = -s_end;

  RdmpModel km = model_;
  // The kernel's phase-end gating takes s_end (with its derivative) from
  // p.phase_end below; km.s_start is its value. The support ends kPhaseEndTolerance (relative) before s_end (rdmp.hpp),
  // so the RK4 stages and sample points placed exactly at the phase end (t = 0
  // and T of both runs) see the gating's limit value 0, not rounding noise in s
  // amplified by the gating's (s_end - |s|)^(1/(2m)) cusp there (which changed
  // the velocity by up to 1e-5 of the limit and made the program discontinuous
  // at the 1e-7 scale of Ipopt's derivative checker).
  km.s_start = -Value(s_end);

  // Basis: centres evenly spaced in time, mapped to the phase; widths as
  // GaussianBasis::FromCentres (neighbouring kernels cross at 1/2).
  std::vector<T> centres(static_cast<size_t>(N)), widths(static_cast<size_t>(N));
  for (int i = 0; i < N; ++i) {
    const double ti = N > 1 ? T_ * i / (N - 1) : 0.5 * T_;
    centres[static_cast<size_t>(i)] = tanh(s0 + alpha_z * ti);
  }
  if (N == 1) {
    widths[0] = T(1.0);
  } else {
    for (int i = 0; i < N; ++i) {
      const T d = i + 1 < N ? centres[i + 1] - centres[i] : centres[i] - centres[i - 1];
      if (!(Value(d) != 0.0)) throw NumericalError("basis centres coincide (alpha_z too large for the basis count)");
      widths[static_cast<size_t>(i)] = T(4.0 * std::log(2.0)) / (d * d);
    }
  }
  rdmp_kernel::Params<T> p;
  p.centres = centres.data();
  p.widths = widths.data();
  p.alpha_y = alpha_y;
  p.alpha_z = alpha_z;
  p.gating_m = m;
  p.phase_end = &s_end;  // the phase-end gating's s_end with its derivative

  // --- least-squares refit of the weights (targets (22) through the kernel) ---
  std::vector<DofMap> demo_maps(static_cast<size_t>(D));
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
    demo_maps[static_cast<size_t>(j)] = MakeDofMap(a, a.y0, a.g, model_.options.amplitude.min_scale);
  }
  std::vector<T> zeros(static_cast<size_t>(D * N), T(0.0)), ones(static_cast<size_t>(D * N), T(1.0));
  std::vector<T> phi(static_cast<size_t>(K) * N), xs(static_cast<size_t>(1 + D)), xd0(static_cast<size_t>(1 + D)),
      xd1(static_cast<size_t>(1 + D)), scratch(static_cast<size_t>(N));
  for (int k = 0; k < K; ++k) {
    const T s = s0 + alpha_z * (demo_.t(k) - demo_.t(0));
    NormalisedGaussianWeights(p.centres, p.widths, N, T(tanh(s)), &phi[static_cast<size_t>(k) * N]);
  }
  const BandedRows phi_rows = PhiRows(phi, K, N);
  const bool two = model_.options.forcing_terms == ForcingTerms::kTwo;
  std::vector<T> w_fwd(static_cast<size_t>(D * N)), w_rev(static_cast<size_t>(D * N));
  std::vector<T> mult(static_cast<size_t>(K) * D), target(static_cast<size_t>(K) * D), mj(static_cast<size_t>(K)),
      tj(static_cast<size_t>(K)), wj(static_cast<size_t>(N));
  for (int dir = 0; dir < (two ? 2 : 1); ++dir) {
    const double ld = dir == 0 ? 1.0 : -1.0;
    for (int k = 0; k < K; ++k) {
      xs[0] = s0 + alpha_z * (demo_.t(k) - demo_.t(0));
      for (int j = 0; j < D; ++j) xs[static_cast<size_t>(1 + j)] = T(demo_.y(k, j));
      p.weights_fwd = p.weights_rev = zeros.data();
      rdmp_kernel::Derivatives(km, demo_maps.data(), ld, p, xs.data(), xd0.data(), scratch.data());
      p.weights_fwd = p.weights_rev = ones.data();
      rdmp_kernel::Derivatives(km, demo_maps.data(), ld, p, xs.data(), xd1.data(), scratch.data());
      for (int j = 0; j < D; ++j) {
        // xdot = F + M f: the forcing's multiplier M and the target ld*ydot - F.
        mult[static_cast<size_t>(k) * D + j] = xd1[static_cast<size_t>(1 + j)] - xd0[static_cast<size_t>(1 + j)];
        target[static_cast<size_t>(k) * D + j] = ld * yd_(k, j) - xd0[static_cast<size_t>(1 + j)];
      }
    }
    std::vector<T>& W = dir == 0 ? w_fwd : w_rev;
    for (int j = 0; j < D; ++j) {
      for (int k = 0; k < K; ++k) {
        mj[static_cast<size_t>(k)] = mult[static_cast<size_t>(k) * D + j];
        tj[static_cast<size_t>(k)] = target[static_cast<size_t>(k) * D + j];
      }
      const std::string what = demo_.source + " DOF '" + demo_.dof_names[static_cast<size_t>(j)] + "'" +
                               (dir == 0 ? " (forward)" : " (reverse)");
      FitLs(phi_rows, phi, mj, tj, model_.options.regression, what, wj.data());
      for (int i = 0; i < N; ++i) W[static_cast<size_t>(j + D * i)] = wj[static_cast<size_t>(i)];
    }
  }
  if (!two) w_rev = w_fwd;
  if (weights_out) {
    *weights_out = w_fwd;
    weights_out->insert(weights_out->end(), w_rev.begin(), w_rev.end());
    return;
  }
  p.weights_fwd = w_fwd.data();
  p.weights_rev = w_rev.data();

  // --- rollouts ---
  const bool acc = options_.a_max.size() > 0;
  const bool smooth = options_.smoothness_weight > 0.0;
  const double delta = 1e-4 * max_step_;  // flow-direction difference for accelerations
  rdmp_kernel::Rk4Scratch<T> rk4;
  std::vector<T> y_fwd, y_rev, x0(static_cast<size_t>(1 + D)), xp(static_cast<size_t>(1 + D)),
      xm(static_cast<size_t>(1 + D)), fp(static_cast<size_t>(1 + D)), fm(static_cast<size_t>(1 + D));
  T e_fwd = T(0.0), e_rev = T(0.0), e_smooth = T(0.0);
  std::vector<DofMap> maps(static_cast<size_t>(D));
  for (const RunInfo& run : runs_) {
    for (int j = 0; j < D; ++j) {
      const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
      const double g = run.goal < 0 ? a.g : options_.goals[static_cast<size_t>(run.goal)](j);
      maps[static_cast<size_t>(j)] = MakeDofMap(a, a.y0, g, model_.options.amplitude.min_scale);
    }
    const std::vector<double>& times = run.reverse ? rev_times_ : fwd_times_;
    const double ld = run.reverse ? -1.0 : 1.0;
    T s_begin;
    if (!run.reverse) {
      s_begin = s0;
      x0[0] = s0;
      for (int j = 0; j < D; ++j) x0[static_cast<size_t>(1 + j)] = T(demo_.y(0, j));
      y_fwd.assign(times.size() * static_cast<size_t>(D), T(0.0));
      rdmp_kernel::RolloutRk4(km, maps.data(), 1.0, p, x0.data(), times, max_step_, y_fwd.data(), &rk4);
    } else {
      // The reversal starts from the forward run's state at T (same goal: the
      // forward run precedes it in runs_).
      s_begin = s0 + alpha_z * T_;
      x0[0] = s_begin;
      for (int j = 0; j < D; ++j) x0[static_cast<size_t>(1 + j)] = y_fwd[static_cast<size_t>(K - 1) * D + j];
      y_rev.assign(times.size() * static_cast<size_t>(D), T(0.0));
      rdmp_kernel::RolloutRk4(km, maps.data(), -1.0, p, x0.data(), times, max_step_, y_rev.data(), &rk4);
    }
    const std::vector<T>& y = run.reverse ? y_rev : y_fwd;
    const int S = run.samples;
    T* cv = constraints + run.first_constraint;
    T* ca = cv + static_cast<size_t>(S) * D;
    for (int i = 0; i < S; ++i) {
      xs[0] = s_begin + ld * alpha_z * times[static_cast<size_t>(i)];
      for (int j = 0; j < D; ++j) xs[static_cast<size_t>(1 + j)] = y[static_cast<size_t>(i) * D + j];
      rdmp_kernel::Derivatives(km, maps.data(), ld, p, xs.data(), xd0.data(), scratch.data());
      for (int j = 0; j < D; ++j) cv[static_cast<size_t>(i) * D + j] = lambda * xd0[static_cast<size_t>(1 + j)] / options_.v_max(j);
      const bool need_acc = acc || (smooth && run.goal < 0 && !run.reverse);
      if (need_acc) {
        for (int c = 0; c <= D; ++c) {
          xp[static_cast<size_t>(c)] = xs[static_cast<size_t>(c)] + delta * xd0[static_cast<size_t>(c)];
          xm[static_cast<size_t>(c)] = xs[static_cast<size_t>(c)] - delta * xd0[static_cast<size_t>(c)];
        }
        rdmp_kernel::Derivatives(km, maps.data(), ld, p, xp.data(), fp.data(), scratch.data());
        rdmp_kernel::Derivatives(km, maps.data(), ld, p, xm.data(), fm.data(), scratch.data());
        for (int j = 0; j < D; ++j) {
          const T a = (fp[static_cast<size_t>(1 + j)] - fm[static_cast<size_t>(1 + j)]) / (2.0 * delta);
          if (acc) ca[static_cast<size_t>(i) * D + j] = lambda * lambda * a / options_.a_max(j);
          if (smooth && run.goal < 0 && !run.reverse) {
            const T an = a * (T_ * T_ / ranges_(j));
            e_smooth += an * an;
          }
        }
      }
    }
    if (run.goal < 0) {
      if (!run.reverse) {
        for (int k = 0; k < K; ++k)
          for (int j = 0; j < D; ++j) {
            const T d = T(100.0) * (y[static_cast<size_t>(k) * D + j] - demo_.y(k, j)) / ranges_(j);
            e_fwd += d * d;
          }
      } else if (options_.reverse_weight > 0.0) {
        for (int i = 0; i < K; ++i)
          for (int j = 0; j < D; ++j) {
            const T d = T(100.0) * (y[static_cast<size_t>(i) * D + j] - demo_.y(rev_index_[static_cast<size_t>(i)], j)) /
                        ranges_(j);
            e_rev += d * d;
          }
      }
    }
  }
  e_fwd /= static_cast<double>(K * D);
  e_rev /= static_cast<double>(K * D);
  e_smooth /= static_cast<double>(fwd_times_.size() * static_cast<size_t>(D));
  const T lengthening = T(100.0) * (T(1.0) / lambda - T(1.0));
  *objective = e_fwd + options_.reverse_weight * e_rev + options_.smoothness_weight * e_smooth +
               options_.duration_weight * lengthening * lengthening;
  *rmse2 = e_fwd;
}

namespace {

// Empty if everything is finite, else what is not.
std::string NonFinite(const Evaluation& e, const std::vector<RunInfo>& runs, int per_sample) {
  auto where = [&](Eigen::Index i) {
    for (auto it = runs.rbegin(); it != runs.rend(); ++it) {
      if (i >= it->first_constraint) {
        const long k = (i - it->first_constraint) / per_sample;
        return "constraint " + std::to_string(i) + " (" + it->name + ", sample " + std::to_string(k) + ")";
      }
    }
    return "constraint " + std::to_string(i);
  };
  if (!std::isfinite(e.objective)) return "the objective";
  for (Eigen::Index i = 0; i < e.constraints.size(); ++i)
    if (!std::isfinite(e.constraints(i))) return where(i);
  if (e.has_derivatives) {
    if (!e.gradient.allFinite()) return "the objective's gradient";
    for (Eigen::Index i = 0; i < e.jacobian.rows(); ++i)
      if (!e.jacobian.row(i).allFinite()) return "the gradient of " + where(i);
  }
  return {};
}

}  // namespace

void GainProblem::ComputeDouble(const Eigen::VectorXd& u, Evaluation* e) const {
  const GainValues g = Gains(u);
  std::array<double, kNumGains> gv = g.v;
  e->u = u;
  e->has_derivatives = false;
  e->constraints.resize(num_constraints_);
  double rmse2 = 0.0;
  EvaluateT<double>(gv, &e->objective, e->constraints.data(), &rmse2, nullptr);
  e->reproduction_rmse_pct = std::sqrt(rmse2);
  e->max_ratio = num_constraints_ ? e->constraints.cwiseAbs().maxCoeff() : 0.0;
}

// The derivatives in Jets of S = max(1, number of free gains other than
// lambda) components. The time scale is not among them: the program rolls out
// at nominal timing and lambda only scales the constraints (velocities by
// lambda, accelerations by lambda^2) and enters the objective's lengthening
// term, so its derivatives are exact in closed form (u = ln lambda):
//   d c_v / du = c_v,   d c_a / du = 2 c_a,
//   d J / du = w_d 2 L dL/du,  L = 100 (1/lambda - 1),  dL/du = -100 / lambda.
// Carrying it in the Jets through every RK4 stage cost a sixth to a third of
// the derivative evaluation for nothing.
template <int S>
void GainProblem::ComputeWithJets(const Eigen::VectorXd& u, Evaluation* e) const {
  using Jet = ceres::Jet<double, S>;
  const GainValues g = Gains(u);
  const int n = num_variables();
  std::array<Jet, kNumGains> gj;
  for (int i = 0; i < kNumGains; ++i) gj[static_cast<size_t>(i)] = Jet(g.v[static_cast<size_t>(i)]);
  std::vector<int> slot(static_cast<size_t>(n), -1);  // Jet component of free gain q (-1: lambda)
  int next = 0;
  for (int q = 0; q < n; ++q) {
    const Gain gi = options_.free[static_cast<size_t>(q)];
    if (gi == Gain::kTimeScale) continue;
    slot[static_cast<size_t>(q)] = next;
    gj[static_cast<size_t>(gi)].v[next++] = g[gi];  // d g / d u = g
  }
  std::vector<Jet> c(static_cast<size_t>(num_constraints_));
  Jet obj, rmse2;
  EvaluateT<Jet>(gj, &obj, c.data(), &rmse2, nullptr);
  e->u = u;
  e->has_derivatives = true;
  e->objective = obj.a;
  e->gradient.resize(n);
  e->constraints.resize(num_constraints_);
  e->jacobian.resize(num_constraints_, n);
  for (int i = 0; i < num_constraints_; ++i) e->constraints(i) = c[static_cast<size_t>(i)].a;
  const double lambda = g[Gain::kTimeScale];
  for (int q = 0; q < n; ++q) {
    const int sq = slot[static_cast<size_t>(q)];
    if (sq >= 0) {
      e->gradient(q) = obj.v[sq];
      for (int i = 0; i < num_constraints_; ++i) e->jacobian(i, q) = c[static_cast<size_t>(i)].v[sq];
      continue;
    }
    const double lengthening = 100.0 * (1.0 / lambda - 1.0);
    e->gradient(q) = options_.duration_weight * 2.0 * lengthening * (-100.0 / lambda);
    for (const RunInfo& run : runs_) {
      const int nv = run.samples * D_;
      const int nc = options_.a_max.size() ? 2 * nv : nv;
      for (int i = 0; i < nc; ++i) {
        const int k = run.first_constraint + i;
        e->jacobian(k, q) = (i < nv ? 1.0 : 2.0) * e->constraints(k);
      }
    }
  }
  e->reproduction_rmse_pct = std::sqrt(rmse2.a);
  e->max_ratio = num_constraints_ ? e->constraints.cwiseAbs().maxCoeff() : 0.0;
}

void GainProblem::ComputeWithDerivatives(const Eigen::VectorXd& u, Evaluation* e) const {
  int s = 0;
  for (Gain g : options_.free) s += g == Gain::kTimeScale ? 0 : 1;
  switch (s) {
    case 0:
    case 1: return ComputeWithJets<1>(u, e);
    case 2: return ComputeWithJets<2>(u, e);
    case 3: return ComputeWithJets<3>(u, e);
    default: return ComputeWithJets<4>(u, e);  // alpha_z, m, alpha_y, epsilon
  }
}

const Evaluation& GainProblem::Evaluate(const Eigen::VectorXd& u, bool with_derivatives) {
  if (u.size() != num_variables())
    throw InputError("gain vector has " + std::to_string(u.size()) + " values; expected " + std::to_string(num_variables()));
  if (deriv_valid_ && deriv_cache_.u == u) {
    ++stats_.cache_hits;
    return deriv_cache_;
  }
  if (!with_derivatives && value_valid_ && value_cache_.u == u) {
    ++stats_.cache_hits;
    return value_cache_;
  }
  const Stopwatch clock;
  Evaluation& e = with_derivatives ? deriv_cache_ : value_cache_;
  bool& valid = with_derivatives ? deriv_valid_ : value_valid_;
  valid = false;
  if (with_derivatives) {
    ComputeWithDerivatives(u, &e);
    ++stats_.derivative_evaluations;
  } else {
    ComputeDouble(u, &e);
    ++stats_.value_evaluations;
  }
  stats_.seconds += clock.seconds();
  const std::string bad = NonFinite(e, runs_, options_.a_max.size() ? 2 * D_ : D_);
  if (!bad.empty()) {
    throw NumericalError(bad + " is not finite at " + Gains(u).ToString());
  }
  valid = true;
  return e;
}

void GainProblem::RefitWeights(const Eigen::VectorXd& u, Eigen::MatrixXd* w_fwd, Eigen::MatrixXd* w_rev) const {
  const GainValues g = Gains(u);
  std::vector<double> w;
  double obj = 0.0, rmse2 = 0.0;
  EvaluateT<double>(g.v, &obj, nullptr, &rmse2, &w);
  const size_t n = static_cast<size_t>(D_) * N_;
  *w_fwd = Eigen::Map<const Eigen::MatrixXd>(w.data(), D_, N_);
  *w_rev = Eigen::Map<const Eigen::MatrixXd>(w.data() + n, D_, N_);
}

RdmpModel GainProblem::BuildModel(const Eigen::VectorXd& u) const {
  const GainValues g = Gains(u);
  RdmpOptions o = model_.options;
  o.alpha_z = g[Gain::kAlphaZ];
  o.alpha_y = g[Gain::kAlphaY];
  o.gating_m = g[Gain::kGatingM];
  o.epsilon = g[Gain::kEpsilon];
  RdmpModel m = LearnRdmp(demo_, o);
  const double lambda = g[Gain::kTimeScale];
  if (lambda != 1.0) {
    // Exact time scaling (option B): running at speed lambda = this model at speed 1.
    m.duration /= lambda;
    m.options.alpha_z *= lambda;
    m.options.alpha_y *= lambda;
    m.w_fwd *= lambda;
    m.w_rev *= lambda;
  }
  m.options.alpha_y_times_duration = m.options.alpha_y * m.duration;
  std::ostringstream os;
  os.precision(6);
  os << "gains tuned under limits (revdmp tune): " << g.ToString();
  if (lambda != 1.0) {
    os << "; time scale " << lambda << " stored by rescaling duration (" << m.duration << " s = T / lambda), alpha_z, "
       << "alpha_y and the weights by lambda";
  }
  m.info.notes.push_back(os.str());
  m.Validate();
  return m;
}

}  // namespace revdmp::tuning
