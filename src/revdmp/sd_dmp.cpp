// Reversible DMP of Sidiropoulos & Doulgeri (ICRA 2021): learning and
// execution. Equations and revdmp's choices in sd_dmp.hpp.
#include "revdmp/sd_dmp.hpp"

#include <cmath>
#include <sstream>

#include "revdmp/error.hpp"

namespace revdmp {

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

// Minimum-jerk transition sigma(x) and its derivatives on [0, 1].
inline void Sigma(double x, double* s0, double* s1, double* s2, double* s3) {
  const double x2 = x * x, x3 = x2 * x;
  *s0 = x3 * (10.0 - 15.0 * x + 6.0 * x2);
  *s1 = 30.0 * x2 - 60.0 * x3 + 30.0 * x2 * x2;
  *s2 = 60.0 * x - 180.0 * x2 + 120.0 * x3;
  *s3 = 60.0 - 360.0 * x + 360.0 * x2;
}

inline double Clamp01(double x) { return x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x); }

void CheckDofInput(const ConstVecRef& v, int n, const char* what) {
  if (v.size() != n) {
    throw InputError(std::string(what) + " has " + std::to_string(v.size()) + " values; expected " +
                     std::to_string(n) + " (one per DOF)");
  }
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    if (!std::isfinite(v(i))) throw InputError(std::string(what) + " value " + std::to_string(i + 1) + " is not finite");
  }
}

}  // namespace

bool SdDmpOptions::IsValid(std::string* error) const {
  if (basis_count < 0) return Violated(error, "basis_count", basis_count, "basis_count >= 0");
  if (!(kernel_overlap > 0.0 && kernel_overlap < 1.0))
    return Violated(error, "kernel_overlap", kernel_overlap, "0 < kernel_overlap < 1");
  if (!(stiffness > 0.0) || !std::isfinite(stiffness)) return Violated(error, "stiffness", stiffness, "stiffness > 0");
  if (!(damping >= 0.0) || !std::isfinite(damping)) return Violated(error, "damping", damping, "damping >= 0 (0 = 2 sqrt(stiffness))");
  if (!(amplitude.degenerate_threshold >= 0.0 && amplitude.degenerate_threshold <= 1.0))
    return Violated(error, "degenerate_threshold", amplitude.degenerate_threshold, "0 <= degenerate_threshold <= 1");
  if (!(amplitude.min_scale > 0.0 && amplitude.min_scale <= 1.0))
    return Violated(error, "min_scale", amplitude.min_scale, "0 < min_scale <= 1");
  if (!(regression.ridge >= 0.0) || !std::isfinite(regression.ridge)) return Violated(error, "ridge", regression.ridge, "ridge >= 0");
  return true;
}

void SdDmpModel::Validate() const {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("model options: " + err);
  const int D = dofs(), N = basis.size();
  if (D < 1) throw InputError("model has no DOF");
  if (N < 1) throw InputError("model has no basis function");
  if (options.basis_count != N)
    throw InputError("model basis_count = " + std::to_string(options.basis_count) + " but " + std::to_string(N) + " centres");
  if (static_cast<int>(amplitude.size()) != D)
    throw InputError("model: expected " + std::to_string(D) + " DOF amplitudes, got " + std::to_string(amplitude.size()));
  if (w.rows() != D || w.cols() != N || !w.allFinite())
    throw InputError("model: weights must be finite and " + std::to_string(D) + " x " + std::to_string(N));
  if (!(duration > 0.0) || !std::isfinite(duration)) throw InputError("model: duration must be > 0");
  if (!(options.damping > 0.0)) throw InputError("model: damping must be resolved (> 0)");
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = amplitude[static_cast<size_t>(j)];
    if (!std::isfinite(a.y0) || !std::isfinite(a.g) || !(a.range > 0.0) || !std::isfinite(a.range) ||
        !(a.amplitude != 0.0) || !std::isfinite(a.amplitude))
      throw InputError("model: amplitude of DOF '" + dof_names[static_cast<size_t>(j)] + "' is invalid");
  }
}

void NormalisedBasisDerivatives(const GaussianBasis& basis, const Eigen::MatrixXd& W, double x, VecRef psi,
                                VecRef a, VecRef b0, VecRef b1, VecRef b2, VecRef b3) {
  // psi_i = exp(-h_i (x - c_i)^2) (scaled by a common factor, which cancels),
  // a_i = -2 h_i (x - c_i):  psi' = a psi,  psi'' = (a^2 - 2h) psi,
  // psi''' = (a^3 - 6 h a) psi.  With N = sum w psi and S = sum psi, b = N/S:
  //   b'   = (N'   - b S') / S
  //   b''  = (N''  - 2 b' S' - b S'') / S
  //   b''' = (N''' - 3 b'' S' - 3 b' S'' - b S''') / S
  const Eigen::VectorXd& c = basis.centres();
  const Eigen::VectorXd& h = basis.widths();
  const int n = basis.size();
  double emin = INFINITY;
  for (int i = 0; i < n; ++i) {
    const double d = x - c(i);
    psi(i) = h(i) * d * d;
    a(i) = -2.0 * h(i) * d;
    emin = psi(i) < emin ? psi(i) : emin;
  }
  double S0 = 0.0, S1 = 0.0, S2 = 0.0, S3 = 0.0;
  b0.setZero();
  b1.setZero();
  b2.setZero();
  b3.setZero();
  const Eigen::Index D = W.rows();
  for (int i = 0; i < n; ++i) {
    const double p = std::exp(emin - psi(i));
    const double ai = a(i);
    const double m1 = ai, m2 = ai * ai - 2.0 * h(i), m3 = ai * ai * ai - 6.0 * h(i) * ai;
    S0 += p;
    S1 += p * m1;
    S2 += p * m2;
    S3 += p * m3;
    for (Eigen::Index j = 0; j < D; ++j) {
      const double wp = W(j, i) * p;
      b0(j) += wp;
      b1(j) += wp * m1;
      b2(j) += wp * m2;
      b3(j) += wp * m3;
    }
  }
  for (Eigen::Index j = 0; j < D; ++j) {
    const double f0 = b0(j) / S0;
    const double f1 = (b1(j) - f0 * S1) / S0;
    const double f2 = (b2(j) - 2.0 * f1 * S1 - f0 * S2) / S0;
    const double f3 = (b3(j) - 3.0 * f2 * S1 - 3.0 * f1 * S2 - f0 * S3) / S0;
    b0(j) = f0;
    b1(j) = f1;
    b2(j) = f2;
    b3(j) = f3;
  }
}

SdDmpModel LearnSdDmp(const Demonstration& demo, const SdDmpOptions& options) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("invalid options: " + err);
  ValidateDemonstration(demo, 5);
  const int K = demo.samples(), D = demo.dofs();
  const double T = demo.duration();
  SdDmpModel model;
  model.options = options;
  SdDmpOptions& o = model.options;
  if (o.basis_count == 0) o.basis_count = DefaultBasisCount(T, K);
  if (o.basis_count > K)
    throw InputError(demo.source + ": " + std::to_string(K) + " samples are fewer than the " +
                     std::to_string(o.basis_count) + " basis functions");
  if (o.damping == 0.0) o.damping = 2.0 * std::sqrt(o.stiffness);
  model.dof_names = demo.dof_names;
  model.duration = T;
  const int N = o.basis_count;
  Eigen::VectorXd centres(N);
  for (int i = 0; i < N; ++i) centres(i) = N > 1 ? static_cast<double>(i) / (N - 1) : 0.5;
  Eigen::VectorXd widths = Eigen::VectorXd::Constant(N, 1.0);
  for (int i = 0; N > 1 && i < N; ++i) {
    const double d = i + 1 < N ? centres(i + 1) - centres(i) : centres(i) - centres(i - 1);
    widths(i) = -4.0 * std::log(o.kernel_overlap) / (d * d);
  }
  model.basis = GaussianBasis(centres, widths);

  model.amplitude.resize(static_cast<size_t>(D));
  for (int j = 0; j < D; ++j) {
    const double range = demo.y.col(j).maxCoeff() - demo.y.col(j).minCoeff();
    model.amplitude[static_cast<size_t>(j)] =
        MakeDofAmplitude(demo.y(0, j), demo.y(K - 1, j), range, o.amplitude, demo.dof_names[static_cast<size_t>(j)]);
  }
  CheckDesignSize(K, N, demo.source);
  Eigen::MatrixXd phi(K, N);
  Eigen::VectorXd row(N);
  for (int k = 0; k < K; ++k) {
    model.basis.Evaluate((demo.t(k) - demo.t(0)) / T, row);
    phi.row(k) = row.transpose();
  }
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(K);
  model.w.resize(D, N);
  model.info.source = demo.source;
  model.info.samples = K;
  model.info.regression = ToString(o.regression.method);
  for (int j = 0; j < D; ++j) {
    const Eigen::VectorXd target = demo.y.col(j);
    model.w.row(j) = FitWeights(phi, ones, target, o.regression,
                                demo.source + " DOF '" + demo.dof_names[static_cast<size_t>(j)] + "' (positions)")
                         .transpose();
    const Eigen::VectorXd fit = phi * model.w.row(j).transpose();
    const double mean = target.mean();
    model.info.target_rms.push_back(std::sqrt((target.array() - mean).square().sum() / K));
    model.info.residual_rms.push_back(std::sqrt((fit - target).squaredNorm() / K));
  }
  model.Validate();
  return model;
}

// ---------------------------------------------------------------------------

SdDmpSystem::SdDmpSystem(const SdDmpModel& model) : model_(model), dofs_(model.dofs()) {
  model_.Validate();
  const int N = model.basis.size();
  psi_.resize(N);
  a_.resize(N);
  r0_.resize(dofs_);
  r1_.resize(dofs_);
  r2_.resize(dofs_);
  r3_.resize(dofs_);
  start_.resize(dofs_);
  goal_.resize(dofs_);
  for (int j = 0; j < dofs_; ++j) {
    start_(j) = model.amplitude[static_cast<size_t>(j)].y0;
    goal_(j) = model.amplitude[static_cast<size_t>(j)].g;
  }
  maps_.resize(static_cast<size_t>(dofs_));
  UpdateMaps();
}

void SdDmpSystem::UpdateMaps() {
  for (int j = 0; j < dofs_; ++j)
    maps_[static_cast<size_t>(j)] =
        MakeDofMap(model_.amplitude[static_cast<size_t>(j)], start_(j), goal_(j), model_.options.amplitude.min_scale);
}

void SdDmpSystem::SetStart(const ConstVecRef& y0) {
  CheckDofInput(y0, dofs_, "start");
  start_ = y0;
  UpdateMaps();
}

void SdDmpSystem::SetGoal(const ConstVecRef& g) {
  CheckDofInput(g, dofs_, "goal");
  goal_ = g;
  UpdateMaps();
}

void SdDmpSystem::Reference(double x, VecRef yd, VecRef dyd, VecRef d2yd, VecRef d3yd) const {
  const double xc = Clamp01(x);
  NormalisedBasisDerivatives(model_.basis, model_.w, xc, psi_, a_, yd, dyd, d2yd, d3yd);
  double s0, s1, s2, s3;
  Sigma(xc, &s0, &s1, &s2, &s3);
  for (int j = 0; j < dofs_; ++j) {
    const DofMap& m = maps_[static_cast<size_t>(j)];
    const double y0d = model_.amplitude[static_cast<size_t>(j)].y0;
    yd(j) = m.y0 + m.S * (yd(j) - y0d) + m.delta * s0;
    dyd(j) = m.S * dyd(j) + m.delta * s1;
    d2yd(j) = m.S * d2yd(j) + m.delta * s2;
    d3yd(j) = m.S * d3yd(j) + m.delta * s3;
  }
}

namespace {
// dx_c/dt: the reference moves while the phase is inside [0, 1] in the
// direction of motion (forward: 0 <= x < 1; backward: 0 < x <= 1).
inline double PhaseRate(double x, double lambda, double T) {
  const bool active = lambda > 0.0 ? (x >= 0.0 && x < 1.0) : (lambda < 0.0 ? (x > 0.0 && x <= 1.0) : false);
  return active ? lambda / T : 0.0;
}
}  // namespace

void SdDmpSystem::Derivatives(double /*t*/, const ConstVecRef& x, VecRef xdot) {
  const double T = model_.duration;
  const double K = model_.options.stiffness, Dg = model_.options.damping;
  const double r = PhaseRate(x(0), lambda_, T);
  Reference(x(0), r0_, r1_, r2_, r3_);
  xdot(0) = lambda_ / T;
  for (int j = 0; j < dofs_; ++j) {
    const double y = x(1 + j), v = x(1 + dofs_ + j);
    xdot(1 + j) = v;
    xdot(1 + dofs_ + j) = r2_(j) * r * r + Dg * (r1_(j) * r - v) + K * (r0_(j) - y);
  }
}

void SdDmpSystem::Jacobian(double /*t*/, const ConstVecRef& x, MatRef J) {
  const double T = model_.duration;
  const double K = model_.options.stiffness, Dg = model_.options.damping;
  const double r = PhaseRate(x(0), lambda_, T);
  const bool inside = x(0) > 0.0 && x(0) < 1.0;
  Reference(x(0), r0_, r1_, r2_, r3_);
  J.setZero();
  for (int j = 0; j < dofs_; ++j) {
    const int iy = 1 + j, iv = 1 + dofs_ + j;
    J(iy, iv) = 1.0;
    J(iv, iy) = -K;
    J(iv, iv) = -Dg;
    // d/dx of ydd_d + D yd_d + K y_d; the clamped phase (and so the
    // reference) does not depend on x outside (0, 1).
    J(iv, 0) = inside ? r3_(j) * r * r + Dg * r2_(j) * r + K * r1_(j) : 0.0;
  }
}

void SdDmpSystem::Roots(double /*t*/, const ConstVecRef& x, VecRef g) {
  g(0) = x(0);
  g(1) = x(0) - 1.0;
}

void SdDmpSystem::StateScale(VecRef scale) const {
  scale(0) = 1.0;
  for (int j = 0; j < dofs_; ++j) {
    const DofMap& m = maps_[static_cast<size_t>(j)];
    const double r = std::abs(m.S) * model_.amplitude[static_cast<size_t>(j)].range + std::abs(m.delta);
    scale(1 + j) = r;
    scale(1 + dofs_ + j) = r / model_.duration;
  }
}

std::string SdDmpSystem::CheckState(double t, const ConstVecRef& x) const {
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x(i))) {
      std::ostringstream os;
      os << "state not finite at t = " << t << " (component " << i << ")";
      return os.str();
    }
  }
  return {};
}

void SdDmpSystem::InitialState(VecRef x) const {
  Reference(0.0, r0_, r1_, r2_, r3_);
  x(0) = 0.0;
  x.segment(1, dofs_) = start_;
  x.tail(dofs_) = r1_ / model_.duration;  // yd_d(0) at lambda = 1
}

void SdDmpSystem::FinalState(VecRef x) const {
  x(0) = 1.0;
  x.segment(1, dofs_) = goal_;
  x.tail(dofs_).setZero();
}

}  // namespace revdmp
