// Orientation columns of a demonstration: recognising them, making them
// continuous, and encoding orientations back into the input's representation.
//
// A demonstration's orientation is given either as a unit quaternion (columns
// qw,qx,qy,qz) or as a rotation vector (rx,ry,rz, as UR robots log), found by
// those header names, or named explicitly (3 names: a rotation vector, 4: a
// quaternion, scalar first). Before learning, rotation vectors are converted to
// quaternions and their flips at pi (the same rotation, a jump of about 2 pi in
// the numbers) removed; quaternion signs are made consistent. A quaternion
// whose norm is off by more than `norm_tolerance` is refused, naming the
// sample; smaller deviations are normalised.
#pragma once

#include <string>
#include <vector>

#include "revdmp/demonstration.hpp"
#include "revdmp/quaternion.hpp"

namespace revdmp {

enum class OrientationRepresentation { kQuaternion, kRotationVector };
std::string ToString(OrientationRepresentation r);
bool FromString(const std::string& s, OrientationRepresentation* r);

struct OrientationColumns {
  /// Empty: recognise qw,qx,qy,qz or rx,ry,rz by name. Otherwise 3 names (a
  /// rotation vector) or 4 (a quaternion w,x,y,z).
  std::vector<std::string> names;
  /// | |q| - 1 | above this refuses the sample; below it q is normalised.
  double norm_tolerance = 1e-3;
};

/// True if the names contain qw,qx,qy,qz or rx,ry,rz.
bool HasOrientationColumns(const std::vector<std::string>& names);

/// A demonstration split into its position DOFs and one orientation.
struct PoseDemonstration {
  Demonstration positions;   // every other column (yd dropped: velocities from positions)
  Eigen::MatrixXd q;         // K x 4 unit quaternions, signs consistent
  /// The input's rotation vectors made continuous (K x 3; the quaternions'
  /// logarithms made continuous for quaternion input).
  Eigen::MatrixXd r;
  OrientationRepresentation representation = OrientationRepresentation::kRotationVector;
  std::vector<std::string> orientation_names;  // as in the input
  int flips = 0;       // rotation-vector flips or quaternion sign changes removed
  int normalised = 0;  // quaternion samples normalised (deviation within tolerance)
};

/// Splits `demo`. Throws InputError naming the source (and the sample and
/// column) if the orientation columns are missing, ambiguous, or a
/// quaternion's norm is off. Appends a note on the flips and normalisations
/// (if there were any).
PoseDemonstration SplitPose(const Demonstration& demo, const OrientationColumns& columns,
                            std::vector<std::string>* notes);

/// `demo` with its orientation columns made continuous in place of the raw
/// ones (rotation vectors without flips; quaternions normalised, signs
/// consistent), if it has exactly one set recognised by name (qw,qx,qy,qz or
/// rx,ry,rz); otherwise unchanged. Appends SplitPose's note. Applied by
/// PrepareDemonstration before glitch detection, which would otherwise take a
/// flip at pi for a jump in the recording.
Demonstration WithContinuousOrientation(Demonstration demo, std::vector<std::string>* notes);

/// Writes q in a representation: 4 values (w >= 0 side nearest `q_ref`, a
/// sign-consistent quaternion) or 3 (the rotation vector nearest `r_ref`).
/// Allocation-free.
void EncodeOrientation(OrientationRepresentation rep, const Quat& q, const Quat& q_ref,
                       const Eigen::Vector3d& r_ref, double* out);
/// Reads 3 or 4 values. A quaternion off unit norm by more than `tolerance`
/// throws InputError naming `what`; otherwise it is normalised.
Quat DecodeOrientation(OrientationRepresentation rep, const double* in, double tolerance, const char* what);
inline int OrientationSize(OrientationRepresentation rep) {
  return rep == OrientationRepresentation::kQuaternion ? 4 : 3;
}

/// Makes the orientation columns (`first`, 3 or 4 of them) of a K x D matrix
/// of rollout outputs continuous in place (rotation vectors: no flips; quaternions:
/// consistent signs). Returns the number of flips removed.
int MakeOrientationContinuous(OrientationRepresentation rep, Eigen::Ref<Eigen::MatrixXd> y, int first);

}  // namespace revdmp
