// Unit quaternions and rotation vectors (SO(3)) for the orientation models.
//
// A quaternion is Eigen::Vector4d (w, x, y, z), the Hamilton convention; q and
// -q are the same rotation. A rotation vector r = theta * u (axis u, angle
// theta in radians) is the logarithm of the rotation: r = 2 log q. All maps
// are robust near theta = 0 (series) and near theta = pi (the angle comes
// from atan2, never from acos of a value near -1), and allocation-free.
#pragma once

#include <Eigen/Core>
#include <string>

namespace revdmp {

using Quat = Eigen::Vector4d;

inline Quat QuatIdentity() { return Quat(1.0, 0.0, 0.0, 0.0); }
/// Hamilton product a * b.
Quat QuatMultiply(const Quat& a, const Quat& b);
/// Conjugate = inverse of a unit quaternion.
inline Quat QuatConjugate(const Quat& q) { return Quat(q(0), -q(1), -q(2), -q(3)); }

/// exp of the rotation vector r: (cos(theta/2), sin(theta/2) u), unit to
/// round-off for any r (including |r| > pi and r = 0).
Quat QuatExp(const Eigen::Vector3d& r);
/// Rotation vector of q (|q| = 1 assumed; the sign is irrelevant): the
/// shortest one, angle in [0, pi]. At exactly pi either of the two is returned.
Eigen::Vector3d QuatLog(const Quat& q);
inline Quat QuatFromRotationVector(const Eigen::Vector3d& r) { return QuatExp(r); }
inline Eigen::Vector3d RotationVectorFromQuat(const Quat& q) { return QuatLog(q); }

/// Angle [rad, in [0, pi]] of q1^-1 q2: the geodesic distance of the two
/// rotations (sign-invariant), from atan2 (accurate at 0 and at pi).
double QuatAngle(const Quat& q1, const Quat& q2);

/// Of the rotation vectors of the same rotation as r ((|r| + 2 pi k) r/|r| for
/// integer k, which include the vectors pointing the other way), the one
/// nearest `reference`.
Eigen::Vector3d NearestRotationVector(const Eigen::Vector3d& r, const Eigen::Vector3d& reference);

/// Makes a K x 3 sequence of rotation vectors continuous in place: every row
/// after the first is replaced by the representative of its rotation nearest
/// the previous row (a flip at pi, the same rotation with a jump of about
/// 2 pi in the numbers, disappears). Returns the number of flips in the
/// input (steps whose numbers jump by more than pi beyond the continuous step).
int MakeRotationVectorsContinuous(Eigen::Ref<Eigen::MatrixXd> r);

/// Makes the signs of a K x 4 quaternion sequence consistent in place (each
/// row on the side of the previous one: q_k . q_{k-1} >= 0). Returns the
/// number of sign changes in the input (consecutive rows with q_k . q_{k-1} < 0).
int MakeQuaternionSignsContinuous(Eigen::Ref<Eigen::MatrixXd> q);

/// [v]x, the cross-product matrix.
Eigen::Matrix3d Skew(const Eigen::Vector3d& v);
/// Inverse right Jacobian of SO(3) at r: for q = q_ref * exp(r),
/// dr/dt = J_r^-1(r) omega_body. Regular for |r| < 2 pi.
Eigen::Matrix3d RightJacobianInverse(const Eigen::Vector3d& r);
/// Inverse left Jacobian: for q = exp(r) * q_ref, dr/dt = J_l^-1(r) omega_world.
Eigen::Matrix3d LeftJacobianInverse(const Eigen::Vector3d& r);
/// Right Jacobian J_r(r) (omega_body = J_r dr/dt).
Eigen::Matrix3d RightJacobian(const Eigen::Vector3d& r);
/// Left Jacobian J_l(r) (omega_world = J_l dr/dt).
Eigen::Matrix3d LeftJacobian(const Eigen::Vector3d& r);

}  // namespace revdmp
