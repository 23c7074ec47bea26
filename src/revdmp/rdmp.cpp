// Reversible DMP: learning and execution. Equations in rdmp.hpp.
#include "revdmp/rdmp.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <vector>

#include "revdmp/error.hpp"
#include "revdmp/rdmp_eval.hpp"
#include "revdmp/rdmp_kernel.hpp"
#include "revdmp/simd.hpp"

namespace revdmp {

std::string ToString(Stabilisation v) { return v == Stabilisation::kStabilised ? "stabilised" : "raw"; }
std::string ToString(LdeForm v) { return v == LdeForm::kNormalised ? "normalised" : "printed"; }
std::string ToString(ForcingTerms v) { return v == ForcingTerms::kSingle ? "single" : "two"; }
std::string ToString(GatingSupport v) { return v == GatingSupport::kAsymptotic ? "asymptotic" : "phase-end"; }
bool FromString(const std::string& s, GatingSupport* v) {
  if (s == "asymptotic") { *v = GatingSupport::kAsymptotic; return true; }
  if (s == "phase-end") { *v = GatingSupport::kPhaseEnd; return true; }
  return false;
}
bool FromString(const std::string& s, Stabilisation* v) {
  if (s == "stabilised") { *v = Stabilisation::kStabilised; return true; }
  if (s == "raw") { *v = Stabilisation::kRaw; return true; }
  return false;
}
bool FromString(const std::string& s, LdeForm* v) {
  if (s == "normalised") { *v = LdeForm::kNormalised; return true; }
  if (s == "printed") { *v = LdeForm::kPrinted; return true; }
  return false;
}
bool FromString(const std::string& s, ForcingTerms* v) {
  if (s == "single") { *v = ForcingTerms::kSingle; return true; }
  if (s == "two") { *v = ForcingTerms::kTwo; return true; }
  return false;
}

namespace {

template <typename T>
bool Violated(std::string* error, const char* name, T value, const char* constraint) {
  if (error) {
    std::ostringstream os;
    os << name << " = " << value << ". Violated constraint: " << constraint;
    *error = os.str();
  }
  return false;
}

}  // namespace

bool RdmpOptions::IsValid(std::string* error) const {
  if (basis_count < 0) return Violated(error, "basis_count", basis_count, "basis_count >= 0");
  if (!(epsilon > 0.0 && epsilon < 1.0)) return Violated(error, "epsilon", epsilon, "0 < epsilon < 1");
  if (!(alpha_z >= 0.0) || !std::isfinite(alpha_z)) return Violated(error, "alpha_z", alpha_z, "alpha_z >= 0 (0 = from epsilon)");
  if (!(alpha_y >= 0.0) || !std::isfinite(alpha_y)) return Violated(error, "alpha_y", alpha_y, "alpha_y >= 0 (0 = from alpha_y_times_duration)");
  if (!(alpha_y_times_duration > 0.0) || !std::isfinite(alpha_y_times_duration))
    return Violated(error, "alpha_y_times_duration", alpha_y_times_duration, "alpha_y_times_duration > 0");
  if (!(gating_m > 0.0) || !std::isfinite(gating_m)) return Violated(error, "gating_m", gating_m, "gating_m > 0");
  if (!(amplitude.degenerate_threshold >= 0.0 && amplitude.degenerate_threshold <= 1.0))
    return Violated(error, "degenerate_threshold", amplitude.degenerate_threshold, "0 <= degenerate_threshold <= 1");
  if (!(amplitude.min_scale > 0.0 && amplitude.min_scale <= 1.0))
    return Violated(error, "min_scale", amplitude.min_scale, "0 < min_scale <= 1");
  if (!(regression.ridge >= 0.0) || !std::isfinite(regression.ridge)) return Violated(error, "ridge", regression.ridge, "ridge >= 0");
  if (!(escape_bound > 1.0)) return Violated(error, "escape_bound", escape_bound, "escape_bound > 1");
  if (smoothing < 0 || smoothing > 1000) return Violated(error, "smoothing", smoothing, "0 <= smoothing <= 1000");
  return true;
}

void RdmpModel::Validate() const {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("model options: " + err);
  const int D = dofs();
  if (D < 1) throw InputError("model has no DOF");
  const int N = basis.size();
  if (N < 1) throw InputError("model has no basis function");
  if (options.basis_count != N)
    throw InputError("model basis_count = " + std::to_string(options.basis_count) + " but " +
                     std::to_string(N) + " centres");
  if (static_cast<int>(amplitude.size()) != D)
    throw InputError("model: expected " + std::to_string(D) + " DOF amplitudes, got " +
                     std::to_string(amplitude.size()));
  if (w_fwd.rows() != D || w_fwd.cols() != N || w_rev.rows() != D || w_rev.cols() != N)
    throw InputError("model: weights must be " + std::to_string(D) + " x " + std::to_string(N));
  if (!w_fwd.allFinite() || !w_rev.allFinite()) throw InputError("model: weights not finite");
  if (!(duration > 0.0) || !std::isfinite(duration)) throw InputError("model: duration must be > 0");
  if (!(options.alpha_z > 0.0) || !(options.alpha_y > 0.0))
    throw InputError("model: alpha_z and alpha_y must be resolved (> 0)");
  if (!std::isfinite(s_start)) throw InputError("model: phase start not finite");
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = amplitude[static_cast<size_t>(j)];
    if (!std::isfinite(a.y0) || !std::isfinite(a.g) || !(a.range > 0.0) || !std::isfinite(a.range) ||
        !(a.amplitude != 0.0) || !std::isfinite(a.amplitude))
      throw InputError("model: amplitude of DOF '" + dof_names[static_cast<size_t>(j)] + "' is invalid");
  }
}

namespace {

using rdmp_kernel::Flip;
using rdmp_kernel::Kappa;

}  // namespace

RdmpModel LearnRdmp(const Demonstration& demo, const RdmpOptions& options) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("invalid options: " + err);
  ValidateDemonstration(demo, 5);
  const int K = demo.samples();
  const int D = demo.dofs();
  const double T = demo.duration();

  RdmpModel model;
  model.options = options;
  model.dof_names = demo.dof_names;
  model.duration = T;
  RdmpOptions& o = model.options;
  if (o.basis_count == 0) o.basis_count = DefaultBasisCount(T, K);
  if (o.basis_count > K) {
    throw InputError(demo.source + ": " + std::to_string(K) + " samples are fewer than the " +
                     std::to_string(o.basis_count) + " basis functions");
  }
  const double s_end = std::atanh(1.0 - o.epsilon);
  if (o.alpha_z == 0.0) o.alpha_z = 2.0 * s_end / T;
  if (o.alpha_y == 0.0) o.alpha_y = o.alpha_y_times_duration / T;
  model.s_start = -s_end;
  const int N = o.basis_count;

  // Centres evenly spaced in time, mapped to the phase.
  Eigen::VectorXd centres(N);
  for (int i = 0; i < N; ++i) {
    const double ti = N > 1 ? T * i / (N - 1) : 0.5 * T;
    centres(i) = std::tanh(model.s_start + o.alpha_z * ti);
  }
  model.basis = GaussianBasis::FromCentres(centres);

  const Eigen::MatrixXd yd = LearningVelocities(demo, o.velocities, &model.info.notes, o.smoothing);
  model.amplitude.resize(static_cast<size_t>(D));
  for (int j = 0; j < D; ++j) {
    const double range = demo.y.col(j).maxCoeff() - demo.y.col(j).minCoeff();
    model.amplitude[static_cast<size_t>(j)] =
        MakeDofAmplitude(demo.y(0, j), demo.y(K - 1, j), range, o.amplitude, demo.dof_names[static_cast<size_t>(j)]);
  }

  // Phase, gating and the basis' window at every sample, stored as banded
  // rows (no dense K x N matrix); rows where the gating is 0 are empty (they
  // do not enter the regression), as in RdmpSystem::Derivatives.
  CheckDesignSize(K, N, demo.source);
  BandedRows phi(N);
  phi.Reserve(K, std::min(N, BandedRows::kTypicalWindow));
  // Two passes: the phase and gating of every sample first (4 at a time,
  // FastGating::Values), then the windows.
  Eigen::VectorXd gate(K), zs(K), ss(K);
  for (int k = 0; k < K; ++k) ss(k) = model.s_start + o.alpha_z * (demo.t(k) - demo.t(0));
  FastGating(o, -model.s_start).Values(ss.data(), K, zs.data(), gate.data());
  std::vector<unsigned char> gated_out(static_cast<size_t>(K));
  for (int k = 0; k < K; ++k) gated_out[static_cast<size_t>(k)] = gate(k) == 0.0;
  phi.AppendBasis(model.basis, zs.data(), K, gated_out.data(), demo.source);

  model.w_fwd.resize(D, N);
  model.w_rev.resize(D, N);
  model.info.source = demo.source;
  model.info.samples = K;
  model.info.regression = ToString(o.regression.method);
  const SharedPhaseRegression regression(std::move(phi), gate, o.regression, demo.source);
  // All targets at once (one pass over the rows for every right-hand side):
  // columns forward 0, reverse 0, forward 1, ... (reverse only with two
  // forcing terms), as the fits were made one after the other.
  const bool two = o.forcing_terms == ForcingTerms::kTwo;
  const int per_dof = two ? 2 : 1;
  Eigen::MatrixXd targets(K, per_dof * D);
  Eigen::VectorXd amplitudes(per_dof * D);
  std::vector<std::string> what;
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = model.amplitude[static_cast<size_t>(j)];
    const double kappa = Kappa(o.lde_form, a.amplitude, 1.0);
    double* target_fwd = targets.col(per_dof * j).data();
    double* target_rev = two ? targets.col(per_dof * j + 1).data() : nullptr;
    for (int k = 0; k < K; ++k) {
      const double y = demo.y(k, j);
      const double L = rdmp_kernel::Lde(o.alpha_y * kappa, a, y);
      const double F_fwd = Flip(o.stabilisation, 1.0, y, a.y0, a.g, a.amplitude) * L;  // lambda = +1
      target_fwd[k] = yd(k, j) - F_fwd;
      if (two) {
        const double F_rev = -Flip(o.stabilisation, -1.0, y, a.y0, a.g, a.amplitude) * L;  // lambda = -1
        // Backward along the demonstration: dy/dt' = -yd = F_rev + c(-1) f_rev.
        target_rev[k] = o.speed_scales_forcing ? F_rev + yd(k, j) : -yd(k, j) - F_rev;
      }
    }
    const std::string dof = demo.source + " DOF '" + demo.dof_names[static_cast<size_t>(j)] + "'";
    what.push_back(dof + " (forward)");
    if (two) what.push_back(dof + " (reverse)");
    amplitudes.segment(per_dof * j, per_dof).setConstant(a.amplitude);
  }
  const Eigen::MatrixXd w = regression.FitMany(amplitudes, targets, what);
  Eigen::MatrixXd w_fwd(N, D), target_fwd(K, D);
  Eigen::VectorXd amplitude_fwd(D);
  for (int j = 0; j < D; ++j) {
    w_fwd.col(j) = w.col(per_dof * j);
    target_fwd.col(j) = targets.col(per_dof * j);
    amplitude_fwd(j) = amplitudes(per_dof * j);
    model.w_fwd.row(j) = w.col(per_dof * j).transpose();
    model.w_rev.row(j) = w.col(per_dof * j + per_dof - 1).transpose();
  }
  const Eigen::MatrixXd fit = regression.PredictMany(amplitude_fwd, w_fwd);
  for (int j = 0; j < D; ++j) {
    model.info.target_rms.push_back(std::sqrt(target_fwd.col(j).squaredNorm() / K));
    model.info.residual_rms.push_back(std::sqrt((fit.col(j) - target_fwd.col(j)).squaredNorm() / K));
  }
  model.Validate();
  return model;
}

// ---------------------------------------------------------------------------

RdmpSystem::RdmpSystem(const RdmpModel& model) : model_(model), dofs_(model.dofs()) {
  model_.Validate();
  params_ = rdmp_kernel::ModelParams(model_);
  const int N = model.basis.size();
  psi_.resize(N);
  forcing_.resize(2 * dofs_);
  scratch_.resize(2 * dofs_);
  df_.resize(dofs_);
  start_.resize(dofs_);
  goal_.resize(dofs_);
  for (int j = 0; j < dofs_; ++j) {
    start_(j) = model.amplitude[static_cast<size_t>(j)].y0;
    goal_(j) = model.amplitude[static_cast<size_t>(j)].g;
  }
  maps_.resize(static_cast<size_t>(dofs_));
  fast_.resize(static_cast<size_t>(dofs_));
  gating_ = FastGating(model.options, -model.s_start);
  UpdateMaps();
}

void RdmpSystem::UpdateMaps() {
  const RdmpOptions& o = model_.options;
  for (int j = 0; j < dofs_; ++j) {
    const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
    const DofMap m = MakeDofMap(a, start_(j), goal_(j), o.amplitude.min_scale);
    maps_[static_cast<size_t>(j)] = m;
    FastDof& f = fast_[static_cast<size_t>(j)];
    f.inv_S = 1.0 / m.S;
    f.kappa_alpha = o.alpha_y * Kappa(o.lde_form, a.amplitude, m.S);
    f.amplitude = a.amplitude;
  }
}

static void CheckInput(const ConstVecRef& v, int n, const char* what) {
  if (v.size() != n) {
    throw InputError(std::string(what) + " has " + std::to_string(v.size()) + " values; expected " +
                     std::to_string(n) + " (one per DOF)");
  }
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v(i))) throw InputError(std::string(what) + " value " + std::to_string(i + 1) + " is not finite");
  }
}

void RdmpSystem::SetStart(const ConstVecRef& y0) {
  CheckInput(y0, dofs_, "start");
  start_ = y0;
  UpdateMaps();
}

void RdmpSystem::SetGoal(const ConstVecRef& g) {
  CheckInput(g, dofs_, "goal");
  goal_ = g;
  UpdateMaps();
}

void RdmpSystem::InitialState(VecRef x) const {
  x(0) = model_.s_start;
  x.tail(dofs_) = start_;
}

void RdmpSystem::FinalState(VecRef x) const {
  x(0) = -model_.s_start;
  x.tail(dofs_) = goal_;
}

double RdmpSystem::PhaseOf(const ConstVecRef& x) const { return std::tanh(x(0)); }

double RdmpSystem::DemoFrame(int j, const ConstVecRef& x) const {
  double z, w;
  PhaseOfState(x(0), &z, &w);
  return rdmp_kernel::DemoFrame(model_.amplitude[static_cast<size_t>(j)], maps_[static_cast<size_t>(j)],
                                fast_[static_cast<size_t>(j)].inv_S, x(1 + j), 0.5 * (1.0 + z));
}

FastGating::FastGating(const RdmpOptions& o, double s_end)
    : end_(MakeGatingEnd(o.gating_support, s_end)),
      m_(o.gating_m),
      inv_2m_(1.0 / (2.0 * o.gating_m)),
      integer_m_(rdmp_kernel::IntegerExponent(o.gating_m)) {}

double FastGating::Base(double s, double z, double w) const {
  double wz;
  if (!rdmp_kernel::GatingArgument(end_, s, z, w, &wz)) return 0.0;
  return rdmp_kernel::GatingBase(wz, m_, integer_m_);
}

double FastGating::Value(double s, double z, double w) const {
  const double q = Base(s, z, w);
  return q > 0.0 ? std::pow(q, inv_2m_) : 0.0;  // rdmp_kernel::GatingFromBase with 1/(2m) kept
}

double FastGating::Derivative(double s, double z, double w, double v) const {
  return rdmp_kernel::GatingDerivative(v, Base(s, z, w), z, w, m_, integer_m_, end_.inv_z_end_sq);
}

void FastGating::Values(const double* s, int n, double* z, double* v) const {
  std::vector<double> em(static_cast<size_t>(n)), q(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) em[static_cast<size_t>(k)] = -2.0 * std::abs(s[k]);
  simd::Expm1NonPositive(em.data(), em.data(), n);
  for (int k = 0; k < n; ++k) {
    double w;  // as PhaseOfState, from the batched e - 1 = expm1(-2|s|)
    PhaseFromExpm1(s[k], em[static_cast<size_t>(k)], &z[k], &w);
    const double b = Base(s[k], z[k], w);
    q[static_cast<size_t>(k)] = b > 0.0 ? b : 1.0;  // the power of 1 is 1, replaced by 0 below
    v[k] = b > 0.0 ? 1.0 : 0.0;
  }
  simd::PowPositive(q.data(), inv_2m_, q.data(), n);
  for (int k = 0; k < n; ++k) v[k] = v[k] > 0.0 ? q[static_cast<size_t>(k)] : 0.0;
}

namespace {

/// f = sum_{i in [lo, hi]} W_i psi_i for the D x N column-major weights W:
/// D-sized accumulators (vectorised for the fixed sizes).
template <int D>
void AccumulateForcing(const double* W, const double* psi, int lo, int hi, double* f) {
  Eigen::Matrix<double, D, 1> acc = Eigen::Matrix<double, D, 1>::Zero();
  for (int i = lo; i <= hi; ++i) acc += Eigen::Map<const Eigen::Matrix<double, D, 1>>(W + D * i) * psi[i];
  Eigen::Map<Eigen::Matrix<double, D, 1>> out(f);
  out = acc;
}

void AccumulateForcing(int D, const double* W, const double* psi, int lo, int hi, double* f) {
  switch (D) {
    case 1: return AccumulateForcing<1>(W, psi, lo, hi, f);
    case 2: return AccumulateForcing<2>(W, psi, lo, hi, f);
    case 3: return AccumulateForcing<3>(W, psi, lo, hi, f);
    case 4: return AccumulateForcing<4>(W, psi, lo, hi, f);
    case 6: return AccumulateForcing<6>(W, psi, lo, hi, f);
    case 7: return AccumulateForcing<7>(W, psi, lo, hi, f);
    default:
      for (int j = 0; j < D; ++j) f[j] = 0.0;
      for (int i = lo; i <= hi; ++i) {
        const double p = psi[i];
        const double* Wi = W + D * i;
        for (int j = 0; j < D; ++j) f[j] += Wi[j] * p;
      }
  }
}

/// The forcing sums f = sum_i W_i psi_i and g = sum_i W_i dpsi_i/dz (dpsi_i/dz
/// = -2 h_i (z - c_i) psi_i) on [lo, hi]; returns sum_i dpsi_i/dz. D-sized
/// accumulators in registers for the fixed sizes.
template <int D>
double AccumulateForcingDerivative(const double* W, const double* c, const double* h, double z, const double* psi, int lo,
                                   int hi, double* f, double* g) {
  using Vec = Eigen::Matrix<double, D, 1>;
  Vec af = Vec::Zero(), ag = Vec::Zero();
  double gsum = 0.0;
  for (int i = lo; i <= hi; ++i) {
    const double dpsi = -2.0 * h[i] * (z - c[i]) * psi[i];
    gsum += dpsi;
    const Eigen::Map<const Vec> Wi(W + D * i);
    af += Wi * psi[i];
    ag += Wi * dpsi;
  }
  Eigen::Map<Vec> fo(f), go(g);
  fo = af;
  go = ag;
  return gsum;
}

double AccumulateForcingDerivative(int D, const double* W, const double* c, const double* h, double z, const double* psi,
                                   int lo, int hi, double* __restrict f, double* __restrict g) {
  switch (D) {
    case 1: return AccumulateForcingDerivative<1>(W, c, h, z, psi, lo, hi, f, g);
    case 2: return AccumulateForcingDerivative<2>(W, c, h, z, psi, lo, hi, f, g);
    case 3: return AccumulateForcingDerivative<3>(W, c, h, z, psi, lo, hi, f, g);
    case 4: return AccumulateForcingDerivative<4>(W, c, h, z, psi, lo, hi, f, g);
    case 6: return AccumulateForcingDerivative<6>(W, c, h, z, psi, lo, hi, f, g);
    case 7: return AccumulateForcingDerivative<7>(W, c, h, z, psi, lo, hi, f, g);
    default: break;
  }
  for (int j = 0; j < D; ++j) f[j] = g[j] = 0.0;
  double gsum = 0.0;
  for (int i = lo; i <= hi; ++i) {
    const double dpsi = -2.0 * h[i] * (z - c[i]) * psi[i];
    gsum += dpsi;
    const double* Wi = W + static_cast<size_t>(D) * static_cast<size_t>(i);
    for (int j = 0; j < D; ++j) {
      f[j] += Wi[j] * psi[i];
      g[j] += Wi[j] * dpsi;
    }
  }
  return gsum;
}

}  // namespace

inline RdmpSystem::PhaseCache& RdmpSystem::CachedPhase(double s) {  // inline: on the step's hot path
  PhaseCache& pc = phase_cache_;
  if (!(s == pc.s)) {  // NaN never hits
    PhaseOfState(s, &pc.z, &pc.w);
    pc.v = gating_.Value(s, pc.z, pc.w);
    if (pc.v == 0.0 && pc.z == pc.z) {
      // Gating off (outside the phase-end support): the forcing is 0 exactly
      // (finite kernels and weights times 0); the kernels are not needed.
      pc.lo = 1;
      pc.hi = 0;
      pc.sum = 1.0;
    } else {
      pc.sum = model_.basis.Window(pc.z, psi_.data(), &pc.lo, &pc.hi, &pc.hint);
    }
    pc.s = s;
    pc.forcing = 0;
  }
  return pc;
}

// The double fast path of rdmp_kernel::Derivatives (the same equations; the
// template serves automatic differentiation and is the reference it is tested
// against, test_rdmp.cpp). Per call: one expm1 for the phase (z = tanh s and
// 1 - z^2 = 1 / cosh^2 s from e = exp(-2|s|), without cancellation), the
// gating (20) from w_z = 1 - (z / z_end)^2 with (1 - w)^m expanded for an
// integer m (1 - (1 - w)^m = w sum_k (1 - w)^k: no cancellation, no log) and
// one pow, the kernels of the window only (basis.hpp), and the weights
// applied on the window before normalising (D divisions instead of N).
// The kernels' window comes from the basis' bisection index (basis.hpp).
void RdmpSystem::Derivatives(double /*t*/, const ConstVecRef& x, VecRef xdot) {
  const RdmpOptions& o = model_.options;
  const double s = x(0);
  // The phase part (z, w, gating, kernels, and the forcing sums per
  // direction) depends on s alone; it is kept for the last s (the same bits
  // give the same results, tested). RK4's second and third stages share
  // their s exactly (ds/dt is constant), and so, in practice, do a step's
  // last stage and the next step's first; CVODE re-evaluates at one time
  // too. In an RK4 step half the calls hit.
  PhaseCache& pc = CachedPhase(s);
  const double z = pc.z, w = pc.w;
  const bool fwd = lambda_ >= 0.0 || o.forcing_terms == ForcingTerms::kSingle;
  const int D = dofs_;
  // Unnormalised forcing sums sum_i W_ji psi_i of the window (the weights
  // applied before normalising: D divisions instead of N).
  const int dir = fwd ? 1 : 2;
  double* f = forcing_.data() + (fwd ? 0 : D);
  if (!(pc.forcing & dir)) {
    AccumulateForcing(D, (fwd ? model_.w_fwd : model_.w_rev).data(), psi_.data(), pc.lo, pc.hi, f);
    pc.forcing |= dir;
  }
  const double cl = o.speed_scales_forcing ? lambda_ : 1.0;
  const double gate = cl * pc.v / pc.sum;  // NaN for a non-finite phase (empty window)
  const double sigma = 0.5 * (1.0 + z);
  const double offset_rate = lambda_ * o.alpha_z * 0.5 * w;
  xdot(0) = lambda_ * o.alpha_z;
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
    const DofMap& m = maps_[static_cast<size_t>(j)];
    const FastDof& fd = fast_[static_cast<size_t>(j)];
    xdot(1 + j) = rdmp_kernel::DofRate(o.stabilisation, lambda_, a, m, fd.inv_S, fd.kappa_alpha, x(1 + j), sigma,
                                       f[j] * gate * fd.amplitude, offset_rate);
  }
}

// The derivatives of Derivatives()'s equations (rdmp_kernel.hpp), analytic;
// tested against central differences (test_rdmp.cpp).
void RdmpSystem::Jacobian(double /*t*/, const ConstVecRef& x, MatRef J) {
  const RdmpOptions& o = model_.options;
  const double s = x(0);
  const PhaseCache& pc = CachedPhase(s);
  const double z = pc.z, w = pc.w;
  rdmp_eval::ForcingPhaseDerivative(model_, lambda_, z, w, pc.v, gating_.Derivative(s, z, w, pc.v), psi_.data(), pc.lo,
                                    pc.hi, pc.sum, scratch_.data(), df_.data());  // df_ = dp/ds
  const double sigma = 0.5 * (1.0 + z);
  J.setZero();
  for (int j = 0; j < dofs_; ++j) {
    const FastDof& fd = fast_[static_cast<size_t>(j)];
    rdmp_eval::DofJacobian(o, lambda_, model_.amplitude[static_cast<size_t>(j)], maps_[static_cast<size_t>(j)], fd.inv_S,
                           fd.kappa_alpha, x(1 + j), sigma, z, w, df_(j), &J(1 + j, 0), &J(1 + j, 1 + j));
  }
}

void rdmp_eval::ForcingPhaseDerivative(const RdmpModel& model, double lambda, double z, double w, double v, double dv_ds,
                                       const double* psi, int lo, int hi, double sum, double* scratch,
                                       double* df) {
  const RdmpOptions& o = model.options;
  const int D = model.dofs();
  if (hi < lo) {
    // No window: the gating is off (the forcing and its derivative are 0),
    // or the phase is not finite.
    const double d = v == 0.0 && z == z ? 0.0 : std::numeric_limits<double>::quiet_NaN();
    for (int j = 0; j < D; ++j) df[j] = d;
    return;
  }
  // With g_i = dpsi_i/dz = -2 h_i (z - c_i) psi_i and the normalised
  // Phi_i = psi_i / sum: f = sum_i W_i psi_i / sum and f' = (sum_i W_i g_i
  // - f sum_i g_i) / sum, over the window (the kernels outside it are
  // < e^-40 of the largest, below the sums' round-off: basis.cpp).
  double* fs = scratch;
  double* gs = scratch + D;
  const bool fwd = lambda >= 0.0 || o.forcing_terms == ForcingTerms::kSingle;
  const double gsum = AccumulateForcingDerivative(D, (fwd ? model.w_fwd : model.w_rev).data(), model.basis.centres().data(),
                                                  model.basis.widths().data(), z, psi, lo, hi, fs, gs);
  const double cl = o.speed_scales_forcing ? lambda : 1.0;
  const double inv_sum = 1.0 / sum;
  for (int j = 0; j < D; ++j) {
    const double f = fs[j] * inv_sum;
    const double fp = (gs[j] - f * gsum) * inv_sum;
    df[j] = cl * model.amplitude[static_cast<size_t>(j)].amplitude * (fp * v * w + f * dv_ds);
  }
}

void RdmpSystem::Roots(double /*t*/, const ConstVecRef& x, VecRef g) {
  const RdmpOptions& o = model_.options;
  // The phase's ends, where a phase-end gating switches the forcing off.
  g(2 * dofs_) = x(0) + model_.s_start;
  g(2 * dofs_ + 1) = x(0) - model_.s_start;
  for (int j = 0; j < dofs_; ++j)
    rdmp_eval::DofRoots(o, model_.amplitude[static_cast<size_t>(j)], DemoFrame(j, x), &g(2 * j), &g(2 * j + 1));
}

void RdmpSystem::StateScale(VecRef scale) const {
  scale(0) = 1.0;
  for (int j = 0; j < dofs_; ++j) {
    const DofMap& m = maps_[static_cast<size_t>(j)];
    scale(1 + j) = std::abs(m.S) * model_.amplitude[static_cast<size_t>(j)].range + std::abs(m.delta);
  }
}

std::string RdmpSystem::CheckState(double t, const ConstVecRef& x) const {
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x(i))) {
      std::ostringstream os;
      os << "state not finite at t = " << t << " (component " << i << ")";
      return os.str();
    }
  }
  if (model_.options.stabilisation == Stabilisation::kRaw) {
    for (int j = 0; j < dofs_; ++j) {
      const DofAmplitude& a = model_.amplitude[static_cast<size_t>(j)];
      const double ybar = DemoFrame(j, x);
      const double mid = 0.5 * (a.y0 + a.g);
      if (std::abs(ybar - mid) >= model_.options.escape_bound * a.range * (1.0 - 1e-9)) {
        std::ostringstream os;
        os << "finite escape of the raw LDE (10): DOF '" << model_.dof_names[static_cast<size_t>(j)]
           << "' reached y = " << x(1 + j) << " at t = " << t << ", beyond " << model_.options.escape_bound
           << " ranges from [y0, g]; the raw LDE is unstable outside [y0, g] (use stabilisation "
              "'stabilised')";
        return os.str();
      }
    }
  }
  return {};
}

}  // namespace revdmp
