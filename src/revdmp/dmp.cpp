// Classic discrete DMP: learning and execution. Equations in dmp.hpp.
#include "revdmp/dmp.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "revdmp/error.hpp"

namespace revdmp {

bool DmpOptions::IsValid(std::string* error) const {
  auto bad = [&](const std::string& msg) {
    if (error) *error = msg;
    return false;
  };
  if (basis_count < 0) return bad("basis_count = " + std::to_string(basis_count) + ". Violated constraint: basis_count >= 0");
  if (!(alpha_y > 0.0) || !std::isfinite(alpha_y)) return bad("alpha_y = " + std::to_string(alpha_y) + ". Violated constraint: alpha_y > 0");
  if (!(beta_y >= 0.0) || !std::isfinite(beta_y)) return bad("beta_y = " + std::to_string(beta_y) + ". Violated constraint: beta_y >= 0 (0 = alpha_y/4)");
  if (!(x_end > 0.0 && x_end < 1.0)) return bad("x_end = " + std::to_string(x_end) + ". Violated constraint: 0 < x_end < 1");
  if (smoothing < 0 || smoothing > 1000) return bad("smoothing = " + std::to_string(smoothing) + ". Violated constraint: 0 <= smoothing <= 1000");
  if (!(regression.ridge >= 0.0)) return bad("ridge = " + std::to_string(regression.ridge) + ". Violated constraint: ridge >= 0");
  if (!(amplitude.min_scale > 0.0 && amplitude.min_scale <= 1.0))
    return bad("min_scale = " + std::to_string(amplitude.min_scale) + ". Violated constraint: 0 < min_scale <= 1");
  return true;
}

void DmpModel::Validate() const {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("model options: " + err);
  const int D = dofs(), N = basis.size();
  if (D < 1 || N < 1) throw InputError("model has no DOF or no basis function");
  if (options.basis_count != N) throw InputError("model basis_count does not match its centres");
  if (static_cast<int>(amplitude.size()) != D) throw InputError("model: one amplitude per DOF expected");
  if (initial_velocity.size() != D || !initial_velocity.allFinite())
    throw InputError("model: initial_velocity must hold " + std::to_string(D) + " finite values");
  if (w.rows() != D || w.cols() != N || !w.allFinite())
    throw InputError("model: weights must be finite and " + std::to_string(D) + " x " + std::to_string(N));
  if (!(duration > 0.0) || !(alpha_x > 0.0) || !(options.beta_y > 0.0)) throw InputError("model: duration, alpha_x, beta_y must be > 0");
}

DmpModel LearnDmp(const Demonstration& demo, const DmpOptions& options) {
  std::string err;
  if (!options.IsValid(&err)) throw InputError("invalid options: " + err);
  ValidateDemonstration(demo, 5);
  const int K = demo.samples(), D = demo.dofs();
  const double T = demo.duration();
  DmpModel model;
  model.options = options;
  DmpOptions& o = model.options;
  if (o.basis_count == 0) o.basis_count = DefaultBasisCount(T, K);
  if (o.basis_count > K)
    throw InputError(demo.source + ": " + std::to_string(K) + " samples are fewer than the " +
                     std::to_string(o.basis_count) + " basis functions");
  if (o.beta_y == 0.0) o.beta_y = o.alpha_y / 4.0;
  model.dof_names = demo.dof_names;
  model.duration = T;
  model.alpha_x = -std::log(o.x_end);
  const int N = o.basis_count;
  const double tau = T;

  Eigen::VectorXd centres(N);
  for (int i = 0; i < N; ++i) {
    const double ti = N > 1 ? T * i / (N - 1) : 0.5 * T;
    centres(i) = std::exp(-model.alpha_x * ti / tau);
  }
  model.basis = GaussianBasis::FromCentres(centres);

  const Eigen::MatrixXd yd = LearningVelocities(demo, o.velocities, &model.info.notes, o.smoothing);
  const Eigen::MatrixXd ydd = SmoothedDerivative(demo.t, yd, o.smoothing);
  model.initial_velocity = yd.row(0).transpose();
  model.amplitude.resize(static_cast<size_t>(D));
  for (int j = 0; j < D; ++j) {
    const double range = demo.y.col(j).maxCoeff() - demo.y.col(j).minCoeff();
    model.amplitude[static_cast<size_t>(j)] =
        MakeDofAmplitude(demo.y(0, j), demo.y(K - 1, j), range, o.amplitude, demo.dof_names[static_cast<size_t>(j)]);
  }
  // The basis' window at every sample as banded rows (no dense K x N
  // matrix; the same regression, learning.hpp).
  CheckDesignSize(K, N, demo.source);
  BandedRows phi(N);
  phi.Reserve(K, std::min(N, BandedRows::kTypicalWindow));
  Eigen::VectorXd xs(K);
  for (int k = 0; k < K; ++k) xs(k) = std::exp(-model.alpha_x * (demo.t(k) - demo.t(0)) / tau);
  phi.AppendBasis(model.basis, xs.data(), K, nullptr, demo.source);
  model.w.resize(D, N);
  model.info.source = demo.source;
  model.info.samples = K;
  model.info.regression = ToString(o.regression.method);
  const SharedPhaseRegression regression(std::move(phi), xs, o.regression, demo.source);
  // All DOFs at once (one pass over the rows for every right-hand side).
  Eigen::MatrixXd target(K, D);
  Eigen::VectorXd amplitudes(D);
  std::vector<std::string> what;
  for (int j = 0; j < D; ++j) {
    const DofAmplitude& a = model.amplitude[static_cast<size_t>(j)];
    for (int k = 0; k < K; ++k)
      target(k, j) = tau * tau * ydd(k, j) - o.alpha_y * (o.beta_y * (a.g - demo.y(k, j)) - tau * yd(k, j));
    amplitudes(j) = a.amplitude;
    what.push_back(demo.source + " DOF '" + demo.dof_names[static_cast<size_t>(j)] + "'");
  }
  const Eigen::MatrixXd w = regression.FitMany(amplitudes, target, what);
  model.w = w.transpose();
  const Eigen::MatrixXd fit = regression.PredictMany(amplitudes, w);
  for (int j = 0; j < D; ++j) {
    model.info.target_rms.push_back(std::sqrt(target.col(j).squaredNorm() / K));
    model.info.residual_rms.push_back(std::sqrt((fit.col(j) - target.col(j)).squaredNorm() / K));
  }
  model.Validate();
  return model;
}

DmpSystem::DmpSystem(const DmpModel& model) : model_(model), dofs_(model.dofs()) {
  model_.Validate();
  const int N = model.basis.size();
  phi_.resize(N);
  dphi_.resize(N);
  f_.resize(dofs_);
  df_.resize(dofs_);
  start_.resize(dofs_);
  goal_.resize(dofs_);
  for (int j = 0; j < dofs_; ++j) {
    start_(j) = model.amplitude[static_cast<size_t>(j)].y0;
    goal_(j) = model.amplitude[static_cast<size_t>(j)].g;
  }
  maps_.resize(static_cast<size_t>(dofs_));
  UpdateMaps();
}

void DmpSystem::UpdateMaps() {
  for (int j = 0; j < dofs_; ++j)
    maps_[static_cast<size_t>(j)] =
        MakeDofMap(model_.amplitude[static_cast<size_t>(j)], start_(j), goal_(j), model_.options.amplitude.min_scale);
}

static void CheckDofVector(const ConstVecRef& v, int n, const char* what) {
  if (v.size() != n)
    throw InputError(std::string(what) + " has " + std::to_string(v.size()) + " values; expected " +
                     std::to_string(n) + " (one per DOF)");
  if (!v.allFinite()) throw InputError(std::string(what) + " is not finite");
}

void DmpSystem::SetStart(const ConstVecRef& y0) {
  CheckDofVector(y0, dofs_, "start");
  start_ = y0;
  UpdateMaps();
}
void DmpSystem::SetGoal(const ConstVecRef& g) {
  CheckDofVector(g, dofs_, "goal");
  goal_ = g;
  UpdateMaps();
}

void DmpSystem::InitialState(VecRef x) const {
  // Phase 1, positions at the start, the demonstrated initial velocity
  // (scaled like the movement): v = tau * S * yd(0).
  x(0) = 1.0;
  x.segment(1, dofs_) = start_;
  for (int j = 0; j < dofs_; ++j)
    x(1 + dofs_ + j) = model_.duration * maps_[static_cast<size_t>(j)].S * model_.initial_velocity(j);
}

void DmpSystem::FinalState(VecRef x) const {
  x(0) = model_.options.x_end;
  x.segment(1, dofs_) = goal_;
  x.tail(dofs_).setZero();
}

void DmpSystem::Derivatives(double /*t*/, const ConstVecRef& x, VecRef xdot) {
  const DmpOptions& o = model_.options;
  const double tau = model_.duration;
  const double ph = x(0);
  if (ForcingOff(ph)) {
    f_.setZero();
  } else {
    model_.basis.Evaluate(ph, phi_);
    f_.noalias() = model_.w * phi_;
  }
  const double k = lambda_ / tau;
  xdot(0) = -k * model_.alpha_x * ph;
  for (int j = 0; j < dofs_; ++j) {
    const DofMap& m = maps_[static_cast<size_t>(j)];
    const double A = m.S * model_.amplitude[static_cast<size_t>(j)].amplitude;
    const double y = x(1 + j), v = x(1 + dofs_ + j);
    xdot(1 + j) = k * v;
    xdot(1 + dofs_ + j) = k * (o.alpha_y * (o.beta_y * (m.g - y) - v) + f_(j) * ph * A);
  }
}

void DmpSystem::Jacobian(double /*t*/, const ConstVecRef& x, MatRef J) {
  const DmpOptions& o = model_.options;
  const double tau = model_.duration;
  const double ph = x(0);
  if (ForcingOff(ph)) {
    f_.setZero();
    df_.setZero();
  } else {
    model_.basis.EvaluateWithDerivative(ph, phi_, dphi_);
    f_.noalias() = model_.w * phi_;
    df_.noalias() = model_.w * dphi_;
  }
  const double k = lambda_ / tau;
  J.setZero();
  J(0, 0) = -k * model_.alpha_x;
  for (int j = 0; j < dofs_; ++j) {
    const DofMap& m = maps_[static_cast<size_t>(j)];
    const double A = m.S * model_.amplitude[static_cast<size_t>(j)].amplitude;
    const int iy = 1 + j, iv = 1 + dofs_ + j;
    J(iy, iv) = k;
    J(iv, iy) = -k * o.alpha_y * o.beta_y;
    J(iv, iv) = -k * o.alpha_y;
    J(iv, 0) = k * A * (df_(j) * ph + f_(j));
  }
}

void DmpSystem::Roots(double /*t*/, const ConstVecRef& x, VecRef g) { g(0) = x(0) - model_.options.x_end; }

void DmpSystem::StateScale(VecRef scale) const {
  scale(0) = 1.0;
  for (int j = 0; j < dofs_; ++j) {
    const DofMap& m = maps_[static_cast<size_t>(j)];
    const double r = std::abs(m.S) * model_.amplitude[static_cast<size_t>(j)].range + std::abs(m.delta);
    scale(1 + j) = r;
    scale(1 + dofs_ + j) = r;
  }
}

std::string DmpSystem::CheckState(double t, const ConstVecRef& x) const {
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x(i))) {
      std::ostringstream os;
      os << "state not finite at t = " << t << " (component " << i << ")";
      return os.str();
    }
  }
  return {};
}

}  // namespace revdmp
