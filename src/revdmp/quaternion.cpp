// Quaternion and rotation-vector maps (quaternion.hpp).
#include "revdmp/quaternion.hpp"

#include <Eigen/Geometry>
#include <cmath>

namespace revdmp {

namespace {
constexpr double kPi = 3.14159265358979323846;
// Below this angle the series are used (their next terms are below 1e-17
// relative there).
constexpr double kSmallAngle = 1e-4;
}  // namespace

Quat QuatMultiply(const Quat& a, const Quat& b) {
  return Quat(a(0) * b(0) - a(1) * b(1) - a(2) * b(2) - a(3) * b(3),
              a(0) * b(1) + a(1) * b(0) + a(2) * b(3) - a(3) * b(2),
              a(0) * b(2) - a(1) * b(3) + a(2) * b(0) + a(3) * b(1),
              a(0) * b(3) + a(1) * b(2) - a(2) * b(1) + a(3) * b(0));
}

Quat QuatExp(const Eigen::Vector3d& r) {
  const double theta = r.norm();
  const double h = 0.5 * theta;
  // sin(theta/2) / theta, with its series near 0.
  const double k = theta < kSmallAngle ? 0.5 - theta * theta / 48.0 : std::sin(h) / theta;
  return Quat(std::cos(h), k * r(0), k * r(1), k * r(2));
}

Eigen::Vector3d QuatLog(const Quat& q_in) {
  const Quat q = q_in(0) < 0.0 ? Quat(-q_in) : q_in;  // w >= 0: angle in [0, pi]
  const Eigen::Vector3d v = q.tail<3>();
  const double n = v.norm();
  const double theta = 2.0 * std::atan2(n, q(0));
  // theta / n, with its series near 0 (theta ~ 2 n / w).
  const double k = n < 0.5 * kSmallAngle ? 2.0 / q(0) * (1.0 - n * n / (3.0 * q(0) * q(0))) : theta / n;
  return k * v;
}

double QuatAngle(const Quat& q1, const Quat& q2) {
  const Quat d = QuatMultiply(QuatConjugate(q1), q2);
  return 2.0 * std::atan2(d.tail<3>().norm(), std::abs(d(0)));
}

Eigen::Vector3d NearestRotationVector(const Eigen::Vector3d& r, const Eigen::Vector3d& reference) {
  const double theta = r.norm();
  if (theta == 0.0) {
    // The identity: 0, or 2 pi k along any axis; along the reference's axis.
    const double nr = reference.norm();
    if (nr < kPi) return r;
    const double k = std::round(nr / (2.0 * kPi));
    return reference * (2.0 * kPi * k / nr);
  }
  const Eigen::Vector3d u = r / theta;
  // Candidates (theta + 2 pi k) u; the distance to the reference is smallest
  // for the k whose length along u is nearest the reference's projection.
  const double p = u.dot(reference);
  const double k = std::round((p - theta) / (2.0 * kPi));
  return (theta + 2.0 * kPi * k) * u;
}

int MakeRotationVectorsContinuous(Eigen::Ref<Eigen::MatrixXd> r) {
  int flips = 0;
  Eigen::Vector3d raw_prev = r.row(0).transpose();
  for (Eigen::Index k = 1; k < r.rows(); ++k) {
    const Eigen::Vector3d prev = r.row(k - 1).transpose();
    const Eigen::Vector3d raw = r.row(k).transpose();
    const Eigen::Vector3d best = NearestRotationVector(raw, prev);
    // A flip: the input's numbers jump by (about) 2 pi more than the
    // continuous sequence moves.
    if ((raw - raw_prev).norm() > (best - prev).norm() + kPi) ++flips;
    raw_prev = raw;
    r.row(k) = best.transpose();
  }
  return flips;
}

int MakeQuaternionSignsContinuous(Eigen::Ref<Eigen::MatrixXd> q) {
  int changes = 0;
  Eigen::Vector4d raw_prev = q.row(0).transpose();
  for (Eigen::Index k = 1; k < q.rows(); ++k) {
    const Eigen::Vector4d raw = q.row(k).transpose();
    if (raw.dot(raw_prev) < 0.0) ++changes;  // a sign change in the input
    raw_prev = raw;
    if (q.row(k).dot(q.row(k - 1)) < 0.0) q.row(k) *= -1.0;
  }
  return changes;
}

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0.0, -v(2), v(1), v(2), 0.0, -v(0), -v(1), v(0), 0.0;
  return s;
}

namespace {

// c(theta) = 1/theta^2 - cot(theta/2) / (2 theta), the coefficient of [r]x^2
// in the inverse Jacobians (series 1/12 + theta^2/720 near 0; regular up to 2 pi).
double InverseJacobianCoefficient(double theta) {
  if (theta < kSmallAngle) return 1.0 / 12.0 + theta * theta / 720.0;
  return 1.0 / (theta * theta) - 0.5 / (theta * std::tan(0.5 * theta));
}

// a = (1 - cos theta) / theta^2, b = (theta - sin theta) / theta^3 of the Jacobians.
void JacobianCoefficients(double theta, double* a, double* b) {
  if (theta < kSmallAngle) {
    const double t2 = theta * theta;
    *a = 0.5 - t2 / 24.0;
    *b = 1.0 / 6.0 - t2 / 120.0;
    return;
  }
  const double s = std::sin(0.5 * theta);
  *a = 2.0 * s * s / (theta * theta);
  *b = (theta - std::sin(theta)) / (theta * theta * theta);
}

}  // namespace

Eigen::Matrix3d RightJacobianInverse(const Eigen::Vector3d& r) {
  const Eigen::Matrix3d S = Skew(r);
  return Eigen::Matrix3d::Identity() + 0.5 * S + InverseJacobianCoefficient(r.norm()) * S * S;
}

Eigen::Matrix3d LeftJacobianInverse(const Eigen::Vector3d& r) {
  const Eigen::Matrix3d S = Skew(r);
  return Eigen::Matrix3d::Identity() - 0.5 * S + InverseJacobianCoefficient(r.norm()) * S * S;
}

Eigen::Matrix3d RightJacobian(const Eigen::Vector3d& r) {
  double a, b;
  JacobianCoefficients(r.norm(), &a, &b);
  const Eigen::Matrix3d S = Skew(r);
  return Eigen::Matrix3d::Identity() - a * S + b * S * S;
}

Eigen::Matrix3d LeftJacobian(const Eigen::Vector3d& r) {
  double a, b;
  JacobianCoefficients(r.norm(), &a, &b);
  const Eigen::Matrix3d S = Skew(r);
  return Eigen::Matrix3d::Identity() + a * S + b * S * S;
}

}  // namespace revdmp
