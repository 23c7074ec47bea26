// MuJoCo peg-in-hole and the recovery driver. See mujoco_sim.hpp.
#include "revdmp/experiments/mujoco_sim.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <mutex>
#include <stdexcept>

#include <Eigen/Geometry>
#include <mujoco/mujoco.h>

#include "revdmp/error.hpp"
#include "revdmp/experiments/contact_sim.hpp"  // CounterUniform
#include "revdmp/fixed_step.hpp"

namespace revdmp {

namespace {

// MuJoCo's default handlers print, append to MUJOCO_LOG.TXT in the working
// directory and (errors) exit the process. Errors become exceptions (MuJoCo
// raises them only for internal failures such as an exhausted stack);
// warnings are silenced here and read from mjData::warning instead.
void MujocoError(const char* msg) { throw NumericalError(std::string("MuJoCo: ") + msg); }
void MujocoWarning(const char*) {}

void InstallHandlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = MujocoError;
    mju_user_warning = MujocoWarning;
  });
}

Eigen::Vector3d V3(const mjtNum* p) { return {p[0], p[1], p[2]}; }

int GeomId(const mjModel* m, const std::string& name) { return mj_name2id(m, mjOBJ_GEOM, name.c_str()); }

}  // namespace

std::string MujocoVersion() { return mj_versionString(); }

// ---------------------------------------------------------------------------
// PegScene

PegScene::PegScene(PegScene&& o) noexcept { *this = std::move(o); }

PegScene& PegScene::operator=(PegScene&& o) noexcept {
  if (this != &o) {
    if (model_) mj_deleteModel(model_);
    model_ = o.model_;
    o.model_ = nullptr;
    path_ = std::move(o.path_);
    peg_body_ = o.peg_body_;
    hole_body_ = o.hole_body_;
    peg_mass_ = o.peg_mass_;
    inertia_tip_ = o.inertia_tip_;
    clearance_ = o.clearance_;
    hole_half_ = o.hole_half_;
    depth_ = o.depth_;
  }
  return *this;
}

PegScene::~PegScene() {
  if (model_) mj_deleteModel(model_);
}

double PegScene::timestep() const { return model_->opt.timestep; }

PegScene PegScene::Load(const std::string& path, const SceneOptions& options) {
  InstallHandlers();
  const std::string where = "scene " + path + ": ";
  if (!std::ifstream(path).good()) throw InputError(where + "cannot open the file");
  char err[1024] = "";
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err, sizeof err);
  if (!m) throw InputError(where + "MuJoCo: " + err);
  PegScene s;
  s.model_ = m;  // owned from here on
  s.path_ = path;
  s.peg_body_ = mj_name2id(m, mjOBJ_BODY, options.peg_body.c_str());
  s.hole_body_ = mj_name2id(m, mjOBJ_BODY, options.hole_body.c_str());
  if (s.peg_body_ < 0) throw InputError(where + "no body named '" + options.peg_body + "' (recovery_mujoco.peg_body)");
  if (s.hole_body_ < 0) throw InputError(where + "no body named '" + options.hole_body + "' (recovery_mujoco.hole_body)");
  const int pb = s.peg_body_, hb = s.hole_body_;
  if (m->body_jntnum[pb] != 1 || m->jnt_type[m->body_jntadr[pb]] != mjJNT_FREE || m->body_parentid[pb] != 0)
    throw InputError(where + "body '" + options.peg_body + "' must be a child of the world with one free joint");
  if (m->body_jntnum[hb] != 0 || m->body_parentid[hb] != 0)
    throw InputError(where + "body '" + options.hole_body + "' must be a static child of the world (no joint)");
  if (m->body_geomnum[pb] != 1 || m->geom_type[m->body_geomadr[pb]] != mjGEOM_BOX)
    throw InputError(where + "body '" + options.peg_body + "' must have exactly one geom, a box");
  const int pg = m->body_geomadr[pb];
  const double a = m->geom_size[3 * pg];
  if (std::abs(m->geom_size[3 * pg + 1] - a) > 1e-12) throw InputError(where + "the peg's box must have a square section");
  // Sides: name prefix, axis, sign.
  struct Side { const char* prefix; int axis; double sign; };
  const Side sides[4] = {{"px_", 0, 1.0}, {"nx_", 0, -1.0}, {"py_", 1, 1.0}, {"ny_", 1, -1.0}};
  auto wall_clearance = [&](const Side& sd) {
    const int g = GeomId(m, std::string(sd.prefix) + "wall");
    if (g < 0 || m->geom_bodyid[g] != hb || m->geom_type[g] != mjGEOM_BOX)
      throw InputError(where + "no box geom '" + sd.prefix + "wall' in body '" + options.hole_body + "'");
    if (m->geom_quat[4 * g] != 1.0) throw InputError(where + "geom '" + sd.prefix + "wall' must not be rotated");
    return sd.sign * m->geom_pos[3 * g + sd.axis] - m->geom_size[3 * g + sd.axis] - a;
  };
  double c = INFINITY;
  for (const Side& sd : sides) c = std::min(c, wall_clearance(sd));
  if (options.clearance != 0.0) {
    if (!(options.clearance > 0.0 && options.clearance <= 2e-3))
      throw InputError(where + "clearance = " + Num(options.clearance) + " m. Violated constraint: 0 < clearance <= 0.002");
    for (const Side& sd : sides) {
      const double delta = options.clearance - wall_clearance(sd);
      for (int g = 0; g < m->ngeom; ++g) {
        const char* name = mj_id2name(m, mjOBJ_GEOM, g);
        if (m->geom_bodyid[g] == hb && name && std::string(name).rfind(sd.prefix, 0) == 0)
          m->geom_pos[3 * g + sd.axis] += sd.sign * delta;
      }
    }
    c = INFINITY;
    for (const Side& sd : sides) c = std::min(c, wall_clearance(sd));
  }
  if (!(c > 0.0)) throw InputError(where + "radial clearance " + Num(c) + " m. Violated constraint: clearance > 0");
  const int bottom = GeomId(m, "bottom");
  if (bottom < 0 || m->geom_bodyid[bottom] != hb) throw InputError(where + "no geom 'bottom' in body '" + options.hole_body + "'");
  s.depth_ = -(m->geom_pos[3 * bottom + 2] + m->geom_size[3 * bottom + 2]);
  if (!(s.depth_ > 2e-3)) throw InputError(where + "hole depth " + Num(s.depth_) + " m. Violated constraint: depth > 0.002");
  if (options.timestep != 0.0) {
    if (!(options.timestep > 0.0 && options.timestep <= 0.01))
      throw InputError(where + "timestep = " + Num(options.timestep) + ". Violated constraint: 0 < timestep <= 0.01");
    m->opt.timestep = options.timestep;
  }
  s.clearance_ = c;
  s.hole_half_ = a + c;
  s.peg_mass_ = m->body_mass[pb];
  const Eigen::Vector3d ip = V3(m->body_ipos + 3 * pb);
  s.inertia_tip_ = std::max(m->body_inertia[3 * pb] + s.peg_mass_ * (ip(1) * ip(1) + ip(2) * ip(2)),
                            m->body_inertia[3 * pb + 1] + s.peg_mass_ * (ip(0) * ip(0) + ip(2) * ip(2)));
  if (!(s.peg_mass_ > 0.0)) throw InputError(where + "the peg has no mass");
  return s;
}

// ---------------------------------------------------------------------------
// PegSim

bool ImpedanceGains::IsValid(std::string* error) const {
  auto bad = [&](const std::string& msg) {
    if (error) *error = msg;
    return false;
  };
  if (!(stiffness > 0.0 && std::isfinite(stiffness))) return bad("stiffness = " + Num(stiffness) + ". Violated constraint: stiffness > 0");
  if (!(rot_stiffness > 0.0 && std::isfinite(rot_stiffness)))
    return bad("rot_stiffness = " + Num(rot_stiffness) + ". Violated constraint: rot_stiffness > 0");
  if (!(damping_ratio >= 0.0 && damping_ratio < 100.0))
    return bad("damping_ratio = " + Num(damping_ratio) + ". Violated constraint: 0 <= damping_ratio < 100");
  return true;
}

PegSim::PegSim(const PegScene& scene, const HolePose& hole, const ImpedanceGains& gains, double filter_hz,
               const Eigen::Vector3d& tip)
    : scene_(&scene), gains_(gains) {
  model_ = mj_copyModel(nullptr, scene.model());
  const int hb = scene.hole_body();
  const Eigen::Vector3d axis(std::cos(hole.tilt_axis), std::sin(hole.tilt_axis), 0.0);
  const Eigen::Quaterniond q(Eigen::AngleAxisd(hole.tilt, axis));
  for (int i = 0; i < 3; ++i) model_->body_pos[3 * hb + i] = hole.top(i);
  model_->body_quat[4 * hb] = q.w();
  model_->body_quat[4 * hb + 1] = q.x();
  model_->body_quat[4 * hb + 2] = q.y();
  model_->body_quat[4 * hb + 3] = q.z();
  hole_top_ = hole.top;
  hole_rot_ = q.toRotationMatrix();
  data_ = mj_makeData(model_);
  const int qa = model_->jnt_qposadr[model_->body_jntadr[scene.peg_body()]];
  for (int i = 0; i < 3; ++i) data_->qpos[qa + i] = tip(i);
  data_->qpos[qa + 3] = 1.0;
  data_->qpos[qa + 4] = data_->qpos[qa + 5] = data_->qpos[qa + 6] = 0.0;
  mj_forward(model_, data_);
  damping_ = 2.0 * gains.damping_ratio * std::sqrt(gains.stiffness * scene.peg_mass());
  rot_damping_ = 2.0 * gains.damping_ratio * std::sqrt(gains.rot_stiffness * scene.peg_inertia_tip());
  filter_a_ = 1.0 - std::exp(-2.0 * M_PI * filter_hz * model_->opt.timestep);
}

PegSim::~PegSim() {
  if (data_) mj_deleteData(data_);
  if (model_) mj_deleteModel(model_);
}

double PegSim::time() const { return data_->time; }
double PegSim::timestep() const { return model_->opt.timestep; }

Eigen::Vector3d PegSim::tip() const { return V3(data_->xpos + 3 * scene_->peg_body()); }

Eigen::Vector3d PegSim::TipInHole() const { return hole_rot_.transpose() * (tip() - hole_top_); }

Eigen::Vector3d PegSim::raw_force() const {
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  const int pb = scene_->peg_body();
  for (int i = 0; i < data_->ncon; ++i) {
    const mjContact& c = data_->contact[i];
    const bool on1 = model_->geom_bodyid[c.geom1] == pb, on2 = model_->geom_bodyid[c.geom2] == pb;
    if (on1 == on2) continue;
    mjtNum cf[6];
    mj_contactForce(model_, data_, i, cf);
    Eigen::Vector3d w = Eigen::Vector3d::Zero();  // force on geom2, world frame (frame rows: normal, tangents)
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) w(b) += cf[a] * c.frame[3 * a + b];
    f += on2 ? w : Eigen::Vector3d(-w);
  }
  return f;
}

double PegSim::MaxPenetration() const {
  double pen = 0.0;
  const int pb = scene_->peg_body();
  for (int i = 0; i < data_->ncon; ++i) {
    const mjContact& c = data_->contact[i];
    if ((model_->geom_bodyid[c.geom1] == pb) != (model_->geom_bodyid[c.geom2] == pb)) pen = std::max(pen, -c.dist);
  }
  return pen;
}

bool PegSim::Advance(int n, const Eigen::Vector3d& from, const Eigen::Vector3d& to, bool impedance) {
  const int pb = scene_->peg_body();
  const int va = model_->jnt_dofadr[model_->body_jntadr[pb]];
  const double h = model_->opt.timestep;
  const Eigen::Vector3d vr = (to - from) / (n * h);
  const Eigen::Vector3d gravity = V3(model_->opt.gravity);
  const double mass = scene_->peg_mass();
  for (int i = 0; i < n; ++i) {
    mjtNum* xf = data_->xfrc_applied + 6 * pb;
    if (impedance) {
      const Eigen::Vector3d r = from + (static_cast<double>(i) / n) * (to - from);
      const Eigen::Vector3d p = tip();
      const Eigen::Vector3d v = V3(data_->qvel + va);  // free joint: velocity of the body origin (the tip), world frame
      const Eigen::Vector3d f = gains_.stiffness * (r - p) + damping_ * (vr - v);
      mjtNum theta[3];
      mju_quat2Vel(theta, data_->xquat + 4 * pb, 1.0);  // rotation vector of the orientation (upright reference)
      Eigen::Map<const Eigen::Matrix<mjtNum, 3, 3, Eigen::RowMajor>> R(data_->xmat + 9 * pb);
      const Eigen::Vector3d omega = R * V3(data_->qvel + va + 3);  // body frame -> world
      const Eigen::Vector3d com = V3(data_->xipos + 3 * pb);
      const Eigen::Vector3d tau = -gains_.rot_stiffness * V3(theta) - rot_damping_ * omega + (p - com).cross(f);
      const Eigen::Vector3d total = gains_.gravity_compensation ? Eigen::Vector3d(f - mass * gravity) : f;
      for (int j = 0; j < 3; ++j) {
        xf[j] = total(j);
        xf[3 + j] = tau(j);
      }
    } else {
      for (int j = 0; j < 6; ++j) xf[j] = 0.0;
    }
    mj_step(model_, data_);
    f_filtered_ += filter_a_ * (raw_force() - f_filtered_);
    if (data_->warning[mjWARN_BADQACC].number > 0 || data_->warning[mjWARN_BADQPOS].number > 0 ||
        data_->warning[mjWARN_BADQVEL].number > 0 || data_->warning[mjWARN_CONTACTFULL].number > 0 ||
        data_->warning[mjWARN_CNSTRFULL].number > 0)
      return false;
  }
  return true;
}

// ---------------------------------------------------------------------------
// Retreat targets and the taught path

RetreatSpec RetreatSpec::Parse(const std::string& text) {
  RetreatSpec r;
  r.label = text;
  auto number = [&](const std::string& s) {
    size_t used = 0;
    double v = NAN;
    try {
      v = std::stod(s, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != s.size() || s.empty() || !std::isfinite(v))
      throw InputError("retreat '" + text + "': expected <x>mm, via, <p>% or start");
    return v;
  };
  if (text == "start") {
    r.kind = Kind::kStart;
  } else if (text == "via") {
    r.kind = Kind::kVia;
  } else if (text.size() > 2 && text.compare(text.size() - 2, 2, "mm") == 0) {
    r.kind = Kind::kDistance;
    r.value = number(text.substr(0, text.size() - 2)) * 1e-3;
    if (!(r.value > 0.0)) throw InputError("retreat '" + text + "': the distance must be > 0");
  } else if (text.size() > 1 && text.back() == '%') {
    r.kind = Kind::kFraction;
    r.value = number(text.substr(0, text.size() - 1)) / 100.0;
    if (!(r.value >= 0.0 && r.value < 1.0)) throw InputError("retreat '" + text + "': the fraction must be in [0, 100)%");
  } else {
    throw InputError("retreat '" + text + "': expected <x>mm, via, <p>% or start");
  }
  return r;
}

TaughtPath::TaughtPath(const Demonstration& demo) {
  const int K = demo.samples(), D = demo.dofs(), w = 7;
  t = demo.t.array() - demo.t(0);
  y.resize(K, D);
  for (int k = 0; k < K; ++k) {
    const int h = std::min({w, k, K - 1 - k});  // symmetric window, shrinking at the ends
    y.row(k) = demo.y.middleRows(k - h, 2 * h + 1).colwise().mean();
  }
  s = Eigen::VectorXd::Zero(K);
  for (int k = 1; k < K; ++k) s(k) = s(k - 1) + (y.row(k) - y.row(k - 1)).norm();
  const Eigen::VectorXd a = y.row(0).transpose(), b = y.row(K - 1).transpose();
  double best = -1.0;
  for (int k = 0; k < K; ++k) {
    const Eigen::VectorXd ab = b - a, p = y.row(k).transpose();
    const double l2 = ab.squaredNorm();
    const double u = l2 > 0.0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
    const double d = (p - a - u * ab).norm();
    if (d > best) {
      best = d;
      via_time = t(k);
    }
  }
}

double TaughtPath::Target(const RetreatSpec& r, double from) const {
  const Eigen::Index K = t.size();
  auto s_at = [&](double time) {  // arc length at a taught time (linear interpolation)
    if (time <= t(0)) return 0.0;
    if (time >= t(K - 1)) return s(K - 1);
    const Eigen::Index i = std::upper_bound(t.data(), t.data() + K, time) - t.data();
    const double u = (time - t(i - 1)) / (t(i) - t(i - 1));
    return s(i - 1) + u * (s(i) - s(i - 1));
  };
  auto t_at = [&](double arc) {  // first taught time at which the arc length reaches `arc`
    if (arc <= 0.0) return 0.0;
    if (arc >= s(K - 1)) return t(K - 1);
    const Eigen::Index i = std::lower_bound(s.data(), s.data() + K, arc) - s.data();
    const double ds = s(i) - s(i - 1);
    return ds > 0.0 ? t(i - 1) + (arc - s(i - 1)) / ds * (t(i) - t(i - 1)) : t(i);
  };
  double target = 0.0;
  switch (r.kind) {
    case RetreatSpec::Kind::kDistance: target = t_at(s_at(from) - r.value); break;
    case RetreatSpec::Kind::kVia: target = via_time; break;
    case RetreatSpec::Kind::kFraction: target = t_at(r.value * s(K - 1)); break;
    case RetreatSpec::Kind::kStart: target = 0.0; break;
  }
  return std::min(target, from);
}

double TaughtPath::Distance(const Eigen::VectorXd& p) const {
  double best2 = INFINITY;  // squared; no allocation per segment
  const Eigen::Index D = y.cols();
  for (Eigen::Index i = 0; i + 1 < y.rows(); ++i) {
    double l2 = 0.0, dot = 0.0;
    for (Eigen::Index j = 0; j < D; ++j) {
      const double ab = y(i + 1, j) - y(i, j);
      l2 += ab * ab;
      dot += (p(j) - y(i, j)) * ab;
    }
    const double u = l2 > 0.0 ? std::clamp(dot / l2, 0.0, 1.0) : 0.0;
    double d2 = 0.0;
    for (Eigen::Index j = 0; j < D; ++j) {
      const double e = p(j) - y(i, j) - u * (y(i + 1, j) - y(i, j));
      d2 += e * e;
    }
    best2 = std::min(best2, d2);
  }
  return std::sqrt(best2);
}

// ---------------------------------------------------------------------------
// The trial

bool MujocoRecoveryOptions::IsValid(double timestep, std::string* error) const {
  auto bad = [&](const std::string& msg) {
    if (error) *error = msg;
    return false;
  };
  std::string e;
  if (!gains.IsValid(&e)) return bad(e);
  if (!(rate > 0.0 && rate <= 10000.0)) return bad("rate = " + Num(rate) + ". Violated constraint: 0 < rate <= 10000");
  const double n = 1.0 / (rate * timestep);
  if (!(std::abs(n - std::round(n)) < 1e-6 * n && std::round(n) >= 1.0))
    return bad("the control period 1/rate = " + Num(1.0 / rate) + " s is not a whole number of MuJoCo timesteps (" +
               Num(timestep) + " s)");
  if (!(filter_hz > 0.0 && filter_hz < 0.5 / timestep))
    return bad("filter_hz = " + Num(filter_hz) + ". Violated constraint: 0 < filter_hz < 1 / (2 timestep)");
  if (!(hole_offset >= 0.0 && hole_offset <= 0.02)) return bad("hole_offset = " + Num(hole_offset) + ". Violated constraint: 0 <= hole_offset <= 0.02");
  if (!(hole_tilt >= 0.0 && hole_tilt <= 20.0)) return bad("hole_tilt = " + Num(hole_tilt) + ". Violated constraint: 0 <= hole_tilt <= 20 (degrees)");
  if (!(threshold > 0.0 && max_force > threshold)) return bad("threshold must be > 0 and below max_force");
  if (!(spiral_step >= 0.0 && ramp >= 0.0)) return bad("spiral_step and ramp must be >= 0");
  if (!(max_attempts >= 1)) return bad("max_attempts must be >= 1");
  if (!(time_limit > 0.0 && time_limit <= 3600.0)) return bad("time_limit must be in (0, 3600] s");
  return true;
}

namespace {

double MinJerk(double u) {
  u = std::clamp(u, 0.0, 1.0);
  return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
}

// The demonstration's DOFs as world axes: the lateral DOFs in order are x and
// y, recovery's z DOF is z. The demonstration has three DOFs (checked by the driver).
struct AxisMap {
  int idx[3];
  AxisMap(int D, int z) {
    int k = 0;
    for (int j = 0; j < D; ++j)
      if (j != z) idx[k++] = j;
    idx[2] = z;
  }
  Eigen::Vector3d ToWorld(const Eigen::VectorXd& y) const { return {y(idx[0]), y(idx[1]), y(idx[2])}; }
  Eigen::VectorXd FromWorld(const Eigen::Vector3d& w) const {
    Eigen::VectorXd y(3);
    for (int i = 0; i < 3; ++i) y(idx[i]) = w(i);
    return y;
  }
};

// State of `sys` at taught time `time` of a forward run, with its positions
// replaced by `pos` and its velocities (second-order models) set to zero.
Eigen::VectorXd StateAt(MovementSystem& sys, double time, const Eigen::VectorXd& pos, double dt) {
  const int D = sys.dofs();
  Eigen::VectorXd x(sys.state_size());
  sys.InitialState(x);
  sys.SetSpeed(1.0);
  const long steps = std::lround(time / dt);
  if (steps > 0) {
    FixedStepIntegrator rk4(FixedStepMethod::kRk4, dt);
    rk4.Reset(sys, 0.0, x);
    for (long k = 0; k < steps; ++k)
      if (!rk4.Step(dt)) break;
    x = rk4.state();
  }
  x.segment(1, D) = pos;
  if (x.size() == 1 + 2 * D) x.tail(D).setZero();
  return x;
}

}  // namespace

HolePose TrialHolePose(const PegScene& scene, const Demonstration& demo, const MujocoRecoveryOptions& o, int trial) {
  const AxisMap map(demo.dofs(), o.z_dof);
  HolePose h;
  const Eigen::Vector3d goal = map.ToWorld(demo.y.row(demo.samples() - 1).transpose());
  // The taught goal sits 1 mm above the hole's bottom.
  h.top = goal + Eigen::Vector3d(0.0, 0.0, scene.depth() - 1e-3);
  const double rr = o.hole_offset * std::sqrt(CounterUniform(o.seed, trial, 0, 1));
  const double a = 2.0 * M_PI * CounterUniform(o.seed, trial, 0, 2);
  h.top(0) += rr * std::cos(a);
  h.top(1) += rr * std::sin(a);
  h.tilt = o.hole_tilt * M_PI / 180.0 * CounterUniform(o.seed, trial, 0, 3);
  h.tilt_axis = 2.0 * M_PI * CounterUniform(o.seed, trial, 0, 4);
  return h;
}

MujocoTrialResult RunMujocoTrial(const PegScene& scene, const ModelSet& set, ModelId m, const Demonstration& demo,
                                 const TaughtPath& taught, const MujocoRecoveryOptions& o, const RetreatSpec& retreat,
                                 int trial, std::vector<std::vector<double>>* path) {
  MujocoTrialResult res;
  const int D = demo.dofs();
  const AxisMap map(D, o.z_dof);
  const double dt = 1.0 / o.rate;
  const int substeps = static_cast<int>(std::lround(dt / scene.timestep()));
  const double T = demo.duration();
  const Eigen::VectorXd y0 = demo.y.row(0).transpose();
  // Workspace: the demonstration's box grown by 0.1 m.
  const Eigen::VectorXd lo = demo.y.colwise().minCoeff().transpose().array() - 0.1;
  const Eigen::VectorXd hi = demo.y.colwise().maxCoeff().transpose().array() + 0.1;

  std::unique_ptr<MovementSystem> fwd, back;
  try {
    fwd = set.Forward(m);
    if (m->reversal == Reversal::kPair) back = set.BackwardPrimitive(m);
  } catch (const NumericalError& e) {
    res.reason = e.what();
    return res;
  }
  const HolePose pose = TrialHolePose(scene, demo, o, trial);
  PegSim sim(scene, pose, o.gains, o.filter_hz, map.ToWorld(y0));
  const Eigen::Matrix3d hole_rot =
      Eigen::AngleAxisd(pose.tilt, Eigen::Vector3d(std::cos(pose.tilt_axis), std::sin(pose.tilt_axis), 0.0)).toRotationMatrix();
  const Eigen::Vector3d goal_point = pose.top + hole_rot * Eigen::Vector3d(0.0, 0.0, -(scene.depth() - 1e-3));

  MovementSystem* active = fwd.get();
  FixedStepIntegrator integ(FixedStepMethod::kRk4, dt);
  Eigen::VectorXd x(active->state_size());
  active->InitialState(x);
  active->SetSpeed(1.0);
  integ.Reset(*active, 0.0, x);

  auto spiral = [&](int k) {
    Eigen::Vector3d off = Eigen::Vector3d::Zero();
    if (k == 0) return off;
    const double golden = M_PI * (3.0 - std::sqrt(5.0));
    const double r = o.spiral_step * std::sqrt(static_cast<double>(k));
    off(0) = r * std::cos(k * golden);
    off(1) = r * std::sin(k * golden);
    return off;
  };
  Eigen::Vector3d off_from = Eigen::Vector3d::Zero(), off_to = Eigen::Vector3d::Zero();
  double ramp_start = 0.0;
  auto offset_at = [&](double t) -> Eigen::Vector3d {
    const double a = o.ramp > 0.0 ? MinJerk((t - ramp_start) / o.ramp) : 1.0;
    return off_from + a * (off_to - off_from);
  };
  // The primitive's positions set to the measured tip (coupled variant).
  auto measured = [&](double t) { return map.FromWorld(sim.tip() - offset_at(t)); };

  enum class Mode { kForward, kBack } mode = Mode::kForward;
  int attempt = 0;
  double progress = 0.0;     // taught time reached (integral of lambda dt)
  double target = 0.0;       // taught time where the current back-off ends
  Eigen::VectorXd y(D), y_next(D);
  auto finish = [&](double t, const std::string& reason) {
    res.time = t;
    res.reason = reason;
    res.final_error = (sim.tip() - goal_point).norm();
    return res;
  };
  const long steps = static_cast<long>(std::ceil(o.time_limit * o.rate));
  for (long k = 0; k <= steps; ++k) {
    const double t = k * dt;
    active->PositionsOf(integ.state(), y);
    const Eigen::Vector3d F = sim.force();
    const double Fn = F.norm();
    res.peak_force = std::max(res.peak_force, Fn);
    const Eigen::Vector3d ref = map.ToWorld(y) + offset_at(t);
    if (path && k % 4 == 0) {  // every 4th control step (31.25 Hz): plots, not analysis
      const Eigen::Vector3d p = sim.tip();
      path->push_back({t, F(0), F(1), F(2), Fn, mode == Mode::kForward ? 1.0 : -1.0, static_cast<double>(attempt), ref(0),
                       ref(1), ref(2), p(0), p(1), p(2)});
    }
    if (Fn > o.max_force) {
      res.damage = true;
      return finish(t, "damage: contact force above max_force");
    }
    if ((y.array() < lo.array()).any() || (y.array() > hi.array()).any() || !y.allFinite())
      return finish(t, "diverged: reference left the workspace");
    if (mode == Mode::kForward) {
      const Eigen::Vector3d q = sim.TipInHole();
      if (std::abs(q(0)) <= scene.hole_half_width() + 1e-4 && std::abs(q(1)) <= scene.hole_half_width() + 1e-4 &&
          q(2) <= -(scene.depth() - 2e-3)) {
        res.success = true;
        res.attempts = attempt + 1;
        return finish(t, "ok");
      }
      if (Fn > o.threshold) {
        ++attempt;
        res.attempts = attempt;
        if (attempt >= o.max_attempts) return finish(t, "attempts exhausted");
        target = taught.Target(retreat, progress);
        const Eigen::VectorXd from = o.coupled ? measured(t) : y;
        if (m->reversal == Reversal::kPair) {
          // Its learned start (the demonstrated goal) and goal (the
          // demonstrated start) are kept: SetStart would rescale the forcing
          // term by the new displacement, which is degenerate for a DOF that
          // ends where it started. Only its state is placed at `from`.
          const Eigen::VectorXd xb = StateAt(*back, std::max(0.0, T - progress), from, dt);
          back->SetSpeed(1.0);
          active = back.get();
          integ.Reset(*active, t, xb);
        } else {
          active->SetSpeed(-1.0);
          if (o.coupled) {
            Eigen::VectorXd xs = integ.state();
            xs.segment(1, D) = from;
            if (xs.size() == 1 + 2 * D) xs.tail(D).setZero();
            integ.Reset(*active, t, xs);
          } else {
            integ.NotifyDiscontinuity();
          }
        }
        mode = Mode::kBack;
        active->PositionsOf(integ.state(), y);
      }
    } else {
      res.retreat_deviation = std::max(res.retreat_deviation, taught.Distance(y));
      if (progress <= target + 1e-9) {  // the retreat has reached its target: retry
        const Eigen::VectorXd from = o.coupled ? measured(t) : y;
        if (m->reversal == Reversal::kPair) {
          const Eigen::VectorXd xf = StateAt(*fwd, target, from, dt);
          fwd->SetSpeed(1.0);
          active = fwd.get();
          integ.Reset(*active, t, xf);
        } else {
          active->SetSpeed(1.0);
          if (o.coupled) {
            Eigen::VectorXd xs = integ.state();
            xs.segment(1, D) = from;
            if (xs.size() == 1 + 2 * D) xs.tail(D).setZero();
            integ.Reset(*active, t, xs);
          } else {
            integ.NotifyDiscontinuity();
          }
        }
        mode = Mode::kForward;
        off_from = offset_at(t);
        off_to = spiral(attempt);
        ramp_start = t;
        active->PositionsOf(integ.state(), y);
      }
    }
    const Eigen::Vector3d ref_now = map.ToWorld(y) + offset_at(t);
    // dmp_pair's second primitive runs at lambda = 1 on its own clock: the
    // taught time goes down while it plays.
    progress += (mode == Mode::kBack ? -1.0 : 1.0) * dt;
    if (!integ.Step(dt)) return finish(t, "integrator: state not finite");
    active->PositionsOf(integ.state(), y_next);
    const Eigen::Vector3d ref_next = map.ToWorld(y_next) + offset_at(t + dt);
    if (!sim.Advance(substeps, ref_now, ref_next)) return finish(t, "physics: MuJoCo reported an unstable state");
  }
  return finish(o.time_limit, "time limit");
}

// ---------------------------------------------------------------------------
// The driver

ExperimentOutput RunMujocoRecovery(const ParamSet& p, const std::vector<DemoItem>& data, int jobs,
                                   const std::string& config_dir) {
  ExperimentOutput out;
  std::vector<ModelId> models;
  for (ModelId m : SelectedModels(p)) {
    if (m->reversal == Reversal::kNone) {
      out.notes.push_back("recovery_mujoco: " + m->name + " skipped (it cannot back off" +
                          (m->name == "dmp" ? std::string(": see dmp_naive and dmp_pair)") : std::string(")")));
      continue;
    }
    models.push_back(m);
  }
  if (models.empty()) throw InputError("config: recovery_mujoco needs one of dmp_naive, dmp_pair, rdmp_single, rdmp_two, sd");
  auto check = [&](bool ok, const std::string& what) {
    if (!ok) throw InputError("config: recovery_mujoco." + what);
  };
  // Everything is checked before any trial runs.
  SceneOptions so;
  so.peg_body = p.Str("recovery_mujoco.peg_body");
  so.hole_body = p.Str("recovery_mujoco.hole_body");
  so.timestep = p.Float("recovery_mujoco.timestep");
  so.clearance = p.Float("recovery_mujoco.clearance");
  check(so.timestep >= 0.0, "timestep must be >= 0 (0: the scene's)");
  check(so.clearance >= 0.0, "clearance must be >= 0 (0: the scene's)");
  std::string scene_path = p.Str("recovery_mujoco.scene");
  check(!scene_path.empty(), "scene must name an MJCF file");
  if (scene_path[0] != '/' && !config_dir.empty()) scene_path = config_dir + "/" + scene_path;
  const PegScene scene = PegScene::Load(scene_path, so);

  MujocoRecoveryOptions o;
  o.rate = p.Float("recovery_mujoco.rate");
  o.filter_hz = p.Float("recovery_mujoco.filter_hz");
  o.gains.stiffness = p.Float("recovery_mujoco.stiffness");
  o.gains.rot_stiffness = p.Float("recovery_mujoco.rot_stiffness");
  o.gains.damping_ratio = p.Float("recovery_mujoco.damping_ratio");
  o.hole_offset = p.Float("recovery_mujoco.hole_offset");
  o.hole_tilt = p.Float("recovery_mujoco.hole_tilt");
  o.threshold = p.Float("recovery_mujoco.threshold");
  o.max_force = p.Float("recovery_mujoco.max_force");
  o.spiral_step = p.Float("recovery_mujoco.spiral_step");
  o.ramp = p.Float("recovery_mujoco.ramp");
  o.max_attempts = static_cast<int>(p.Int("recovery_mujoco.max_attempts"));
  o.time_limit = p.Float("recovery_mujoco.time_limit");
  o.seed = static_cast<std::uint64_t>(p.Int("experiment.seed"));
  std::string err;
  check(o.IsValid(scene.timestep(), &err), err);
  const long long trials = p.Int("recovery_mujoco.trials");
  check(trials >= 1 && trials <= 100000, "trials must be in [1, 10^5]");
  std::vector<RetreatSpec> retreats;
  for (const std::string& r : p.StrList("recovery_mujoco.retreats")) {
    try {
      retreats.push_back(RetreatSpec::Parse(r));
    } catch (const InputError& e) {
      throw InputError(std::string("config: recovery_mujoco.retreats: ") + e.what());
    }
  }
  check(!retreats.empty(), "retreats must not be empty");
  const std::vector<std::string> variants = p.StrList("recovery_mujoco.variants");
  check(!variants.empty(), "variants must not be empty");
  const std::string z_name = p.Str("recovery_mujoco.z_dof");
  std::vector<const DemoItem*> usable;
  std::vector<int> z_of;
  for (const DemoItem& item : data) {
    int z = -1;
    for (int j = 0; j < item.demo.dofs(); ++j)
      if (item.demo.dof_names[static_cast<size_t>(j)] == z_name) z = j;
    if (z < 0 || item.demo.dofs() != 3) {
      out.notes.push_back("recovery_mujoco: " + item.name + " skipped: needs 3 DOFs, one named '" + z_name + "'");
      continue;
    }
    usable.push_back(&item);
    z_of.push_back(z);
  }
  if (usable.empty()) throw InputError("config: recovery_mujoco: no demonstration with 3 DOFs and one named '" + z_name + "' (recovery_mujoco.z_dof)");
  out.notes.push_back("recovery_mujoco: MuJoCo " + MujocoVersion() + ", scene " + p.Str("recovery_mujoco.scene") + ", timestep " +
                      Num(scene.timestep()) + " s, control " + Num(o.rate) + " Hz, radial clearance " +
                      Num(scene.clearance()) + " m, depth " + Num(scene.depth()) + " m");
  const int n_traj = static_cast<int>(std::min<long long>(p.Int("experiment.trajectories"), trials));

  Table t;
  t.name = "recovery_mujoco";
  t.header = {"demo", "variant", "retreat", "model", "trial", "success", "time_s", "attempts", "peak_force_N",
              "damage", "retreat_dev_mm", "final_error_mm", "reason"};
  out.summary.name = "summary";
  out.summary.header = {"demo", "variant", "retreat", "model", "trials", "success_rate", "damage", "attempts_exhausted",
                        "time_limit", "diverged", "attempts_mean", "peak_force_N_max", "retreat_dev_mm_median",
                        "retreat_dev_mm_max", "final_error_mm_median"};
  AddStatsHeader(&out.summary.header, "time_s");
  const int n = static_cast<int>(trials), M = static_cast<int>(models.size());
  const int R = static_cast<int>(retreats.size()), V = static_cast<int>(variants.size());
  for (size_t di = 0; di < usable.size(); ++di) {
    const DemoItem& item = *usable[di];
    const Demonstration& demo = item.demo;
    const ModelSet set = ModelSet::Learn(demo, p, models);
    const TaughtPath taught(demo);
    auto options_of = [&](int vi) {
      MujocoRecoveryOptions oo = o;
      oo.z_dof = z_of[di];
      oo.coupled = variants[static_cast<size_t>(vi)] == "coupled";
      return oo;
    };
    // Cell (variant, retreat, model) c, trial i: index c * n + i.
    const int cells = V * R * M;
    std::vector<MujocoTrialResult> results(static_cast<size_t>(cells) * static_cast<size_t>(n));
    ParallelFor(cells * n, jobs, [&](int idx) {
      const int c = idx / n, trial = idx % n;
      const int vi = c / (R * M), ri = (c / M) % R, mi = c % M;
      results[static_cast<size_t>(idx)] = RunMujocoTrial(scene, set, models[static_cast<size_t>(mi)], demo, taught,
                                                         options_of(vi), retreats[static_cast<size_t>(ri)], trial);
    });
    for (int c = 0; c < cells; ++c) {
      const int vi = c / (R * M), ri = (c / M) % R, mi = c % M;
      const std::vector<std::string> key = {item.name, variants[static_cast<size_t>(vi)], retreats[static_cast<size_t>(ri)].label,
                                            ToString(models[static_cast<size_t>(mi)])};
      std::vector<double> times, devs, errs;
      int ok = 0, damage = 0, exhausted = 0, limit = 0, diverged = 0;
      double attempts = 0.0, fmax = 0.0;
      for (int trial = 0; trial < n; ++trial) {
        const MujocoTrialResult& r = results[static_cast<size_t>(c) * n + trial];
        std::vector<std::string> row = key;
        row.insert(row.end(), {std::to_string(trial), r.success ? "1" : "0", Num(r.time), std::to_string(r.attempts),
                               Num(r.peak_force), r.damage ? "1" : "0", Num(r.retreat_deviation * 1e3),
                               Num(r.final_error * 1e3), r.reason});
        t.Add(std::move(row));
        if (r.success) {
          ++ok;
          times.push_back(r.time);
        }
        devs.push_back(r.retreat_deviation * 1e3);
        errs.push_back(r.final_error * 1e3);
        damage += r.damage;
        exhausted += r.reason == "attempts exhausted";
        limit += r.reason == "time limit";
        diverged += r.reason.rfind("diverged", 0) == 0;
        attempts += r.attempts;
        fmax = std::max(fmax, r.peak_force);
      }
      const Stats ds = Summarise(devs), es = Summarise(errs);
      std::vector<std::string> row = key;
      row.insert(row.end(), {std::to_string(n), Num(static_cast<double>(ok) / n), std::to_string(damage),
                             std::to_string(exhausted), std::to_string(limit), std::to_string(diverged), Num(attempts / n),
                             Num(fmax), Num(ds.median), Num(ds.max), Num(es.median)});
      AddStatsCells(&row, Summarise(times));
      out.summary.Add(std::move(row));
    }
    // Trajectories for plots: the first n_traj trials in which some strategy
    // backed off, every variant, retreat and model, re-run with the path recorded.
    std::vector<int> saved;
    for (int trial = 0; trial < n && static_cast<int>(saved.size()) < n_traj; ++trial) {
      bool backed_off = false;
      for (int c = 0; c < cells; ++c) backed_off |= results[static_cast<size_t>(c) * n + trial].attempts > 1;
      if (backed_off) saved.push_back(trial);
    }
    if (saved.empty() || di >= static_cast<size_t>(std::max(n_traj, 0))) continue;
    const int S = static_cast<int>(saved.size());
    std::vector<std::vector<std::vector<double>>> paths(static_cast<size_t>(cells * S));
    ParallelFor(cells * S, jobs, [&](int idx) {
      const int c = idx / S, si = idx % S;
      const int vi = c / (R * M), ri = (c / M) % R, mi = c % M;
      RunMujocoTrial(scene, set, models[static_cast<size_t>(mi)], demo, taught, options_of(vi),
                     retreats[static_cast<size_t>(ri)], saved[static_cast<size_t>(si)], &paths[static_cast<size_t>(idx)]);
    });
    Table tr;
    tr.name = "recovery_mujoco_" + std::to_string(di);
    tr.header = {"demo", "variant", "retreat", "model", "trial", "t", "force_x_N", "force_y_N", "force_z_N", "force_N",
                 "direction", "attempt", "ref_x", "ref_y", "ref_z", "tip_x", "tip_y", "tip_z"};
    for (int c = 0; c < cells; ++c) {
      const int vi = c / (R * M), ri = (c / M) % R, mi = c % M;
      for (int si = 0; si < S; ++si)
        for (const auto& prow : paths[static_cast<size_t>(c * S + si)]) {
          std::vector<std::string> cells_row = {item.name, variants[static_cast<size_t>(vi)],
                                                retreats[static_cast<size_t>(ri)].label,
                                                ToString(models[static_cast<size_t>(mi)]), std::to_string(saved[static_cast<size_t>(si)])};
          for (double v : prow) cells_row.push_back(Num(v));
          tr.Add(std::move(cells_row));
        }
    }
    out.trajectories.push_back(std::move(tr));
  }
  out.metrics.push_back(std::move(t));
  return out;
}

}  // namespace revdmp
