// Classic quaternion DMP baseline (orientation_dmp.hpp).
#include "revdmp/orientation_dmp.hpp"

#include <cmath>
#include <sstream>

#include "revdmp/error.hpp"
#include "revdmp/learning.hpp"

namespace revdmp {

void QuaternionDmpModel::Validate() const {
  dmp.Validate();
  const int N = dmp.basis.size();
  if (w.rows() != 3 || w.cols() != N || !w.allFinite())
    throw InputError("quaternion DMP model: orientation weights must be finite, 3 x " + std::to_string(N));
  if (dmp.dofs() != positions() || dofs() != positions() + OrientationSize(representation))
    throw InputError("quaternion DMP model: DOF names do not match positions + orientation");
  if (std::abs(q0.norm() - 1.0) > 1e-9 || std::abs(qg.norm() - 1.0) > 1e-9 || !eta0.allFinite())
    throw InputError("quaternion DMP model: start/goal orientation invalid");
}

QuaternionDmpModel LearnQuaternionDmp(const Demonstration& demo, const QuaternionDmpOptions& options) {
  QuaternionDmpModel m;
  m.options = options;
  PoseDemonstration pd = SplitPose(demo, options.columns, &m.info.notes);
  const int K = demo.samples();
  if (pd.positions.dofs() == 0)
    throw InputError(demo.source + ": the quaternion DMP baseline needs at least one position column");
  m.representation = pd.representation;
  m.position_names = pd.positions.dof_names;
  m.orientation_names = pd.orientation_names;
  m.dof_names = m.position_names;
  m.dof_names.insert(m.dof_names.end(), m.orientation_names.begin(), m.orientation_names.end());
  m.flips = pd.flips;
  m.q0 = pd.q.row(0).transpose();
  m.qg = pd.q.row(K - 1).transpose();
  m.r0 = pd.r.row(0).transpose();
  m.dmp = LearnDmp(pd.positions, options.dmp);
  const DmpOptions& o = m.dmp.options;
  const double tau = m.dmp.duration;
  // World-frame rotation vectors xi = log(q * conj(q0)) and omega = J_l(xi) dxi/dt.
  Demonstration dx;
  dx.source = demo.source + " orientation";
  dx.t = demo.t;
  dx.dof_names = {"xi0", "xi1", "xi2"};
  dx.y.resize(K, 3);
  for (int k = 0; k < K; ++k)
    dx.y.row(k) = QuatLog(QuatMultiply(pd.q.row(k).transpose(), QuatConjugate(m.q0))).transpose();
  MakeRotationVectorsContinuous(dx.y);
  const Eigen::MatrixXd xid = LearningVelocities(dx, o.velocities, nullptr, o.smoothing);
  Eigen::MatrixXd eta(K, 3);
  for (int k = 0; k < K; ++k)
    eta.row(k) = (tau * LeftJacobian(dx.y.row(k).transpose()) * xid.row(k).transpose()).transpose();
  const Eigen::MatrixXd etad = FiniteDifferenceVelocities(demo.t, eta);
  m.eta0 = eta.row(0).transpose();
  const int N = m.dmp.basis.size();
  Eigen::MatrixXd phi(K, N), target(K, 3);
  Eigen::VectorXd x(K), row(N);
  for (int k = 0; k < K; ++k) {
    x(k) = std::exp(-m.dmp.alpha_x * (demo.t(k) - demo.t(0)) / tau);
    m.dmp.basis.Evaluate(x(k), row);
    phi.row(k) = row.transpose();
    const Eigen::Vector3d eg = QuatLog(QuatMultiply(m.qg, QuatConjugate(pd.q.row(k).transpose())));
    target.row(k) = (tau * etad.row(k).transpose() - o.alpha_y * (o.beta_y * eg - eta.row(k).transpose())).transpose();
  }
  const SharedPhaseRegression reg(phi, x, o.regression, demo.source + " orientation");
  const Eigen::MatrixXd W = reg.FitMany(Eigen::VectorXd::Ones(3), target,
                                        {demo.source + " omega_0", demo.source + " omega_1", demo.source + " omega_2"});
  m.w = W.transpose();
  std::vector<std::string> notes = std::move(m.info.notes);
  m.info = m.dmp.info;
  m.info.source = demo.source;
  m.info.notes.insert(m.info.notes.begin(), notes.begin(), notes.end());
  m.duration = m.dmp.duration;
  m.Validate();
  return m;
}

QuaternionDmpSystem::QuaternionDmpSystem(const QuaternionDmpModel& model)
    : model_(model), P_(model.positions()), dmp_((model.Validate(), model.dmp)) {
  const int O = OrientationSize(model.representation);
  start_.resize(P_ + O);
  goal_.resize(P_ + O);
  start_.head(P_) = dmp_.start();
  goal_.head(P_) = dmp_.goal();
  qs_ = model.q0;
  qg_ = model.qg;
  r_ref_ = model.r0;
  EncodeOrientation(model.representation, qs_, qs_, r_ref_, start_.data() + P_);
  EncodeOrientation(model.representation, qg_, qs_, r_ref_, goal_.data() + P_);
  phi_.resize(model.dmp.basis.size());
}

void QuaternionDmpSystem::SetStart(const ConstVecRef& y0) {
  if (y0.size() != dofs()) throw InputError("start has " + std::to_string(y0.size()) + " values; expected " + std::to_string(dofs()));
  qs_ = DecodeOrientation(model_.representation, y0.data() + P_, model_.options.columns.norm_tolerance,
                          "start orientation");
  dmp_.SetStart(y0.head(P_));
  start_ = y0;
  if (model_.representation == OrientationRepresentation::kRotationVector) r_ref_ = y0.tail<3>();
  else start_.tail<4>() = qs_;
}

void QuaternionDmpSystem::SetGoal(const ConstVecRef& g) {
  if (g.size() != dofs()) throw InputError("goal has " + std::to_string(g.size()) + " values; expected " + std::to_string(dofs()));
  qg_ = DecodeOrientation(model_.representation, g.data() + P_, model_.options.columns.norm_tolerance,
                          "goal orientation");
  dmp_.SetGoal(g.head(P_));
  goal_ = g;
  if (model_.representation == OrientationRepresentation::kQuaternion) goal_.tail<4>() = qg_;
}

void QuaternionDmpSystem::InitialState(VecRef x) const {
  dmp_.InitialState(x.head(1 + 2 * P_));
  x.segment<3>(1 + 2 * P_).setZero();
  x.tail<3>() = model_.eta0;
}

void QuaternionDmpSystem::FinalState(VecRef x) const {
  dmp_.FinalState(x.head(1 + 2 * P_));
  x.segment<3>(1 + 2 * P_) = QuatLog(QuatMultiply(qg_, QuatConjugate(qs_)));
  x.tail<3>().setZero();
}

Quat QuaternionDmpSystem::OrientationOf(const ConstVecRef& x) const {
  return QuatMultiply(QuatExp(x.segment<3>(1 + 2 * P_)), qs_);
}

void QuaternionDmpSystem::PositionsOf(const ConstVecRef& x, VecRef y) const {
  y.head(P_) = x.segment(1, P_);
  EncodeOrientation(model_.representation, OrientationOf(x), qs_, r_ref_, y.data() + P_);
}

void QuaternionDmpSystem::Derivatives(double t, const ConstVecRef& x, VecRef xdot) {
  dmp_.Derivatives(t, x.head(1 + 2 * P_), xdot.head(1 + 2 * P_));
  const DmpOptions& o = model_.dmp.options;
  const double tau = model_.dmp.duration;
  const double phase = x(0);
  const Eigen::Vector3d xi = x.segment<3>(1 + 2 * P_);
  const Eigen::Vector3d eta = x.tail<3>();
  const Quat q = QuatMultiply(QuatExp(xi), qs_);
  const Eigen::Vector3d eg = QuatLog(QuatMultiply(qg_, QuatConjugate(q)));
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  if (!(o.forcing_ends_at_T && phase < o.x_end)) {
    model_.dmp.basis.Evaluate(phase, phi_);
    f.noalias() = model_.w * phi_;
    f *= phase;
  }
  const double r = lambda_ / tau;
  xdot.tail<3>() = r * (o.alpha_y * (o.beta_y * eg - eta) + f);
  xdot.segment<3>(1 + 2 * P_) = LeftJacobianInverse(xi) * (r * eta);
}

std::string QuaternionDmpSystem::CheckState(double t, const ConstVecRef& x) const {
  std::string err = dmp_.CheckState(t, x.head(1 + 2 * P_));
  if (!err.empty()) return err;
  if (!x.tail<6>().allFinite()) {
    std::ostringstream os;
    os << "orientation state not finite at t = " << t;
    return os.str();
  }
  return {};
}

}  // namespace revdmp
