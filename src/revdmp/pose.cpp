// Reversible pose model (pose.hpp).
#include "revdmp/pose.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <sstream>

#include "revdmp/error.hpp"
#include "revdmp/learning.hpp"

namespace revdmp {

std::string ToString(OrientationForm f) {
  return f == OrientationForm::kLogComponents ? "log-components" : "angular-velocity";
}
bool FromString(const std::string& s, OrientationForm* f) {
  if (s == "log-components") { *f = OrientationForm::kLogComponents; return true; }
  if (s == "angular-velocity") { *f = OrientationForm::kAngularVelocity; return true; }
  return false;
}

std::string ToString(OrientationGoalMap m) {
  return m == OrientationGoalMap::kRotateTranslate ? "rotate-translate" : "scale-rotate";
}
bool FromString(const std::string& s, OrientationGoalMap* m) {
  if (s == "rotate-translate") { *m = OrientationGoalMap::kRotateTranslate; return true; }
  if (s == "scale-rotate") { *m = OrientationGoalMap::kScaleRotate; return true; }
  return false;
}

void PoseModel::Validate() const {
  rdmp.Validate();
  const int O = OrientationSize(representation);
  if (static_cast<int>(orientation_names.size()) != O)
    throw InputError("pose model: " + std::to_string(orientation_names.size()) + " orientation names for a " +
                     ToString(representation));
  if (dofs() != positions() + O) throw InputError("pose model: output names do not match positions + orientation");
  const int inner = options.form == OrientationForm::kLogComponents ? positions() + 3 : positions();
  if (rdmp.dofs() != inner)
    throw InputError("pose model: the reversible DMP has " + std::to_string(rdmp.dofs()) + " DOFs; expected " +
                     std::to_string(inner));
  if (std::abs(q0.norm() - 1.0) > 1e-9 || std::abs(qg.norm() - 1.0) > 1e-9 || !r0.allFinite())
    throw InputError("pose model: start/goal orientation not a unit quaternion");
  if (options.form == OrientationForm::kAngularVelocity) {
    const int N = rdmp.basis.size();
    if (w_fwd.rows() != 3 || w_fwd.cols() != N || w_rev.rows() != 3 || w_rev.cols() != N)
      throw InputError("pose model: orientation weights must be 3 x " + std::to_string(N));
    if (!w_fwd.allFinite() || !w_rev.allFinite()) throw InputError("pose model: orientation weights not finite");
    if (!(angle_amplitude > 0.0) || !(angle_range > 0.0) || !(angle >= 0.0) || !start_axis.allFinite())
      throw InputError("pose model: orientation amplitude invalid");
  }
}

namespace {

// Rotation vectors of q0^-1 q_k, continuous (K x 3).
Eigen::MatrixXd RelativeRotationVectors(const Eigen::MatrixXd& q, const Quat& q0) {
  Eigen::MatrixXd xi(q.rows(), 3);
  for (Eigen::Index k = 0; k < q.rows(); ++k)
    xi.row(k) = QuatLog(QuatMultiply(QuatConjugate(q0), q.row(k).transpose())).transpose();
  MakeRotationVectorsContinuous(xi);
  return xi;
}

}  // namespace

PoseModel LearnPose(const Demonstration& demo, const PoseOptions& options) {
  PoseModel m;
  m.options = options;
  PoseDemonstration pd = SplitPose(demo, options.columns, &m.info.notes);
  const int K = demo.samples();
  const int P = pd.positions.dofs();
  m.representation = pd.representation;
  m.position_names = pd.positions.dof_names;
  m.orientation_names = pd.orientation_names;
  m.dof_names = m.position_names;
  m.dof_names.insert(m.dof_names.end(), m.orientation_names.begin(), m.orientation_names.end());
  m.flips = pd.flips;
  m.q0 = pd.q.row(0).transpose();
  m.qg = pd.q.row(K - 1).transpose();
  m.r0 = pd.r.row(0).transpose();
  const Eigen::MatrixXd xi = RelativeRotationVectors(pd.q, m.q0);

  if (options.form == OrientationForm::kLogComponents) {
    Demonstration d = pd.positions;
    d.y.conservativeResize(K, P + 3);
    d.y.rightCols(3) = xi;
    for (int c = 0; c < 3; ++c) d.dof_names.push_back(m.orientation_names[0] + ".log" + std::to_string(c));
    m.rdmp = LearnRdmp(d, options.rdmp);
    m.log_goal = xi.row(K - 1).transpose();
    m.log_range = xi.rowwise().norm().maxCoeff();
    if (!(m.log_range > 0.0)) m.log_range = 1.0;
  } else {
    if (P == 0)
      throw InputError(demo.source + ": the angular-velocity orientation form needs at least one position column");
    m.rdmp = LearnRdmp(pd.positions, options.rdmp);
    const RdmpOptions& o = m.rdmp.options;
    const int N = m.rdmp.basis.size();
    // Body angular velocity of the demonstration: omega = J_r(xi) dxi/dt.
    Demonstration dx;
    dx.source = demo.source + " orientation";
    dx.t = demo.t;
    dx.y = xi;
    dx.dof_names = {"xi0", "xi1", "xi2"};
    const Eigen::MatrixXd xid = LearningVelocities(dx, o.velocities, nullptr, o.smoothing);
    m.angle = QuatAngle(m.q0, m.qg);
    m.angle_range = 0.0;
    for (int k = 0; k < K; ++k) {
      const Quat qk = pd.q.row(k).transpose();
      m.angle_range = std::max({m.angle_range, QuatAngle(qk, m.q0), QuatAngle(qk, m.qg)});
    }
    if (!(m.angle_range > 0.0)) m.angle_range = 1.0;  // never turns: 1 rad, as a constant DOF's range of 1
    m.angle_amplitude = std::max(m.angle, m.angle_range);
    m.start_axis = QuatLog(QuatMultiply(QuatConjugate(m.qg), m.q0));
    const bool two = o.forcing_terms == ForcingTerms::kTwo;
    Eigen::MatrixXd targets(K, 6);
    for (int k = 0; k < K; ++k) {
      const Quat qk = pd.q.row(k).transpose();
      const Eigen::Vector3d omega = RightJacobian(xi.row(k).transpose()) * xid.row(k).transpose();
      const Eigen::Vector3d e = QuatLog(QuatMultiply(QuatConjugate(m.qg), qk));
      const double d = e.norm();
      const Eigen::Vector3d L = -o.alpha_y * e * (m.angle - d) / m.angle_amplitude;
      const double phi_fwd = o.stabilisation == Stabilisation::kStabilised && d > m.angle ? -1.0 : 1.0;
      targets.row(k).head<3>() = (omega - phi_fwd * L).transpose();  // lambda = +1
      // lambda = -1 along the time-inverted demonstration: -omega = -L - f_rev (option B)
      // or -omega = -L + f_rev (p = f).
      const Eigen::Vector3d rev = o.speed_scales_forcing ? Eigen::Vector3d(omega - L) : Eigen::Vector3d(L - omega);
      targets.row(k).tail<3>() = rev.transpose();
    }
    // The positions' phase, gating and basis at every sample.
    Eigen::VectorXd ss(K), zs(K), gate(K), row(N);
    for (int k = 0; k < K; ++k) ss(k) = m.rdmp.s_start + o.alpha_z * (demo.t(k) - demo.t(0));
    FastGating(o, -m.rdmp.s_start).Values(ss.data(), K, zs.data(), gate.data());
    Eigen::MatrixXd phi = Eigen::MatrixXd::Zero(K, N);
    for (int k = 0; k < K; ++k) {
      if (gate(k) == 0.0) continue;
      m.rdmp.basis.Evaluate(zs(k), row);
      phi.row(k) = row.transpose();
    }
    const SharedPhaseRegression reg(phi, gate, o.regression, demo.source + " orientation");
    const int M = two ? 6 : 3;
    std::vector<std::string> what;
    for (int c = 0; c < M; ++c)
      what.push_back(demo.source + " orientation omega_" + std::to_string(c % 3) + (c < 3 ? " (forward)" : " (reverse)"));
    const Eigen::MatrixXd W =
        reg.FitMany(Eigen::VectorXd::Constant(M, m.angle_amplitude), targets.leftCols(M), what);
    m.w_fwd = W.leftCols(3).transpose();
    m.w_rev = two ? Eigen::MatrixXd(W.rightCols(3).transpose()) : m.w_fwd;
  }
  std::vector<std::string> notes = std::move(m.info.notes);
  m.info = m.rdmp.info;
  m.info.source = demo.source;
  m.info.notes.insert(m.info.notes.begin(), notes.begin(), notes.end());
  m.duration = m.rdmp.duration;
  m.Validate();
  return m;
}

// ---------------------------------------------------------------------------

PoseSystem::PoseSystem(const PoseModel& model)
    : model_(model), P_(model.positions()), rdmp_((model.Validate(), model.rdmp)) {
  const int O = OrientationSize(model.representation);
  start_.resize(P_ + O);
  goal_.resize(P_ + O);
  rdmp_start_ = rdmp_.start();
  rdmp_goal_ = rdmp_.goal();
  for (int j = 0; j < P_; ++j) {
    start_(j) = rdmp_start_(j);
    goal_(j) = rdmp_goal_(j);
  }
  qs_ = model.q0;
  qg_ = model.qg;
  r_ref_ = model.r0;
  EncodeOrientation(model.representation, qs_, qs_, r_ref_, start_.data() + P_);
  EncodeOrientation(model.representation, qg_, qs_, r_ref_, goal_.data() + P_);
  psi_.resize(model.rdmp.basis.size());
  xbar_.resize(4 + P_);
  xbar_dot_.resize(4 + P_);
  gating_ = FastGating(model.rdmp.options, -model.rdmp.s_start);
  Update();
}

void PoseSystem::SetSpeed(double lambda) {
  lambda_ = lambda;
  rdmp_.SetSpeed(lambda);
}

namespace {

void CheckValues(const ConstVecRef& v, int n, const char* what) {
  if (v.size() != n)
    throw InputError(std::string(what) + " has " + std::to_string(v.size()) + " values; expected " +
                     std::to_string(n) + " (the positions, then the orientation)");
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (!std::isfinite(v(i))) throw InputError(std::string(what) + " value " + std::to_string(i + 1) + " is not finite");
}

}  // namespace

void PoseSystem::SetStart(const ConstVecRef& y0) {
  CheckValues(y0, dofs(), "start");
  const Quat q = DecodeOrientation(model_.representation, y0.data() + P_, model_.options.columns.norm_tolerance,
                                   "start orientation");
  qs_ = q;
  start_.head(P_) = y0.head(P_);
  if (model_.representation == OrientationRepresentation::kRotationVector) {
    r_ref_ = y0.tail<3>();
    start_.tail<3>() = r_ref_;
  } else {
    start_.tail<4>() = q;
  }
  Update();
}

void PoseSystem::SetGoal(const ConstVecRef& g) {
  CheckValues(g, dofs(), "goal");
  qg_ = DecodeOrientation(model_.representation, g.data() + P_, model_.options.columns.norm_tolerance,
                          "goal orientation");
  goal_.head(P_) = g.head(P_);
  if (model_.representation == OrientationRepresentation::kRotationVector)
    goal_.tail<3>() = g.tail<3>();
  else
    goal_.tail<4>() = qg_;
  Update();
}

namespace {

// The smallest rotation taking the direction of a onto that of b (I if either is 0).
Eigen::Matrix3d AlignRotation(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  if (!(a.norm() > 0.0) || !(b.norm() > 0.0)) return Eigen::Matrix3d::Identity();
  return Eigen::Quaterniond::FromTwoVectors(a, b).toRotationMatrix();
}

}  // namespace

void PoseSystem::Update() {
  rdmp_start_.head(P_) = start_.head(P_);
  rdmp_goal_.head(P_) = goal_.head(P_);
  const RdmpOptions& o = model_.rdmp.options;
  const Eigen::Vector3d rel = QuatLog(QuatMultiply(QuatConjugate(qs_), qg_));
  if (model_.options.form == OrientationForm::kLogComponents) {
    // The RDMP keeps the demonstrated xi start (0) and goal; the map does the rest.
    rdmp_start_.tail<3>().setZero();
    rdmp_goal_.tail<3>() = model_.log_goal;
    // The representative of q_s^-1 q_g nearest the demonstrated one (a
    // demonstration may turn by more than pi).
    xi_goal_ = NearestRotationVector(rel, model_.log_goal);
    const double dn = model_.log_goal.norm();
    const bool degenerate = !(dn > 0.0) || dn < o.amplitude.degenerate_threshold * model_.log_range;
    const Eigen::Matrix3d R = degenerate ? Eigen::Matrix3d::Identity() : AlignRotation(model_.log_goal, xi_goal_);
    if (model_.options.goal_map == OrientationGoalMap::kScaleRotate && !degenerate) {
      const double S = std::max(xi_goal_.norm() / dn, o.amplitude.min_scale);
      M_ = S * R;
      Minv_ = R.transpose() / S;
    } else {
      M_ = R;
      Minv_ = R.transpose();
    }
    delta_ = xi_goal_ - M_ * model_.log_goal;
  } else {
    xi_goal_ = rel;
    D_ = QuatAngle(qs_, qg_);
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    S_ = 1.0;
    if (model_.angle > 0.0 && model_.angle >= o.amplitude.degenerate_threshold * model_.angle_range) {
      S_ = std::max(D_ / model_.angle, o.amplitude.min_scale);
      R = AlignRotation(model_.start_axis, QuatLog(QuatMultiply(QuatConjugate(qg_), qs_)));
    }
    A_ = S_ * model_.angle_amplitude;
    SR_ = S_ * R;
  }
  rdmp_.SetStart(rdmp_start_);
  rdmp_.SetGoal(rdmp_goal_);
}

double PoseSystem::Transition(double s, double* dsigma_ds) const {
  const double s0 = model_.rdmp.s_start, span = -2.0 * s0;
  const double tau = (s - s0) / span;
  if (!(tau > 0.0) || !(tau < 1.0)) {
    *dsigma_ds = 0.0;
    return tau >= 1.0 ? 1.0 : 0.0;
  }
  const double c = tau * (1.0 - tau);
  *dsigma_ds = 30.0 * c * c / span;
  return tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
}

void PoseSystem::ToDemoFrame(const ConstVecRef& x, VecRef xbar) const {
  xbar.head(1 + P_) = x.head(1 + P_);
  double ds;
  xbar.tail<3>() = Minv_ * (x.tail<3>() - delta_ * Transition(x(0), &ds));
}

void PoseSystem::InitialState(VecRef x) const {
  x(0) = model_.rdmp.s_start;
  x.segment(1, P_) = start_.head(P_);
  x.tail<3>().setZero();
}

void PoseSystem::FinalState(VecRef x) const {
  x(0) = -model_.rdmp.s_start;
  x.segment(1, P_) = goal_.head(P_);
  x.tail<3>() = xi_goal_;
}

Quat PoseSystem::OrientationOf(const ConstVecRef& x) const {
  return QuatMultiply(qs_, QuatExp(x.tail<3>()));
}

void PoseSystem::PositionsOf(const ConstVecRef& x, VecRef y) const {
  y.head(P_) = x.segment(1, P_);
  EncodeOrientation(model_.representation, OrientationOf(x), qs_, r_ref_, y.data() + P_);
}

void PoseSystem::Derivatives(double t, const ConstVecRef& x, VecRef xdot) {
  if (model_.options.form == OrientationForm::kLogComponents) {
    // The RDMP in the demonstration frame; xi = M xibar + Delta sigma(s).
    ToDemoFrame(x, xbar_);
    rdmp_.Derivatives(t, xbar_, xbar_dot_);
    xdot.head(1 + P_) = xbar_dot_.head(1 + P_);
    double dsigma_ds;
    Transition(x(0), &dsigma_ds);
    xdot.tail<3>() = M_ * xbar_dot_.tail<3>() + delta_ * (dsigma_ds * xbar_dot_(0));
    return;
  }
  rdmp_.Derivatives(t, x.head(1 + P_), xdot.head(1 + P_));
  const RdmpOptions& o = model_.rdmp.options;
  const double s = x(0);
  const Eigen::Vector3d xi = x.tail<3>();
  const Quat q = QuatMultiply(qs_, QuatExp(xi));
  const Eigen::Vector3d e = QuatLog(QuatMultiply(QuatConjugate(qg_), q));
  const double d = e.norm();
  const double phi = o.stabilisation == Stabilisation::kStabilised && lambda_ >= 0.0 && d > D_ ? -1.0 : 1.0;
  Eigen::Vector3d omega = (lambda_ * phi * -o.alpha_y * (D_ - d) / A_) * e;
  double z, w;
  PhaseOfState(s, &z, &w);
  const double v = gating_.Value(s, z, w);
  if (v != 0.0) {
    int lo, hi;
    const double sum = model_.rdmp.basis.Window(z, psi_.data(), &lo, &hi, &hint_);
    const bool fwd = lambda_ >= 0.0 || o.forcing_terms == ForcingTerms::kSingle;
    const Eigen::MatrixXd& W = fwd ? model_.w_fwd : model_.w_rev;
    Eigen::Vector3d f = Eigen::Vector3d::Zero();
    for (int i = lo; i <= hi; ++i) f += W.col(i) * psi_(i);
    const double cl = o.speed_scales_forcing ? lambda_ : 1.0;
    omega += (cl * v / sum * model_.angle_amplitude) * (SR_ * f);
  }
  xdot.tail<3>() = RightJacobianInverse(xi) * omega;
}

void PoseSystem::Roots(double t, const ConstVecRef& x, VecRef g) {
  const int n = rdmp_.num_roots();
  if (model_.options.form == OrientationForm::kLogComponents) {
    ToDemoFrame(x, xbar_);
    rdmp_.Roots(t, xbar_, g.head(n));
    g(n) = 1.0;  // no kink of its own
    return;
  }
  rdmp_.Roots(t, x.head(1 + P_), g.head(n));
  // The kink of the stabilisation: the angle to the goal crosses D.
  const Quat q = OrientationOf(x);
  g(n) = (QuatAngle(qg_, q) - D_) / A_;
}

void PoseSystem::StateScale(VecRef scale) const {
  if (model_.options.form == OrientationForm::kLogComponents) {
    rdmp_.StateScale(scale);
    scale.tail<3>().setConstant(std::max(model_.log_range, xi_goal_.norm()));
    return;
  }
  rdmp_.StateScale(scale.head(1 + P_));
  scale.tail<3>().setConstant(A_);
}

std::string PoseSystem::CheckState(double t, const ConstVecRef& x) const {
  if (model_.options.form == OrientationForm::kLogComponents) {
    VectorXd xbar(x.size());
    ToDemoFrame(x, xbar);
    return rdmp_.CheckState(t, xbar);
  }
  std::string err = rdmp_.CheckState(t, x.head(1 + P_));
  if (!err.empty()) return err;
  if (!x.tail<3>().allFinite()) {
    std::ostringstream os;
    os << "orientation state not finite at t = " << t;
    return os.str();
  }
  return {};
}

}  // namespace revdmp
