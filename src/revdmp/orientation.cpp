// Orientation columns (orientation.hpp).
#include "revdmp/orientation.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "revdmp/error.hpp"

namespace revdmp {

std::string ToString(OrientationRepresentation r) {
  return r == OrientationRepresentation::kQuaternion ? "quaternion" : "rotation-vector";
}
bool FromString(const std::string& s, OrientationRepresentation* r) {
  if (s == "quaternion") { *r = OrientationRepresentation::kQuaternion; return true; }
  if (s == "rotation-vector") { *r = OrientationRepresentation::kRotationVector; return true; }
  return false;
}

namespace {

const std::vector<std::string> kQuatNames = {"qw", "qx", "qy", "qz"};
const std::vector<std::string> kRotvecNames = {"rx", "ry", "rz"};

int IndexOf(const std::vector<std::string>& names, const std::string& n) {
  const auto it = std::find(names.begin(), names.end(), n);
  return it == names.end() ? -1 : static_cast<int>(it - names.begin());
}

bool HasAll(const std::vector<std::string>& names, const std::vector<std::string>& wanted) {
  for (const auto& w : wanted) if (IndexOf(names, w) < 0) return false;
  return true;
}

}  // namespace

bool HasOrientationColumns(const std::vector<std::string>& names) {
  return HasAll(names, kQuatNames) || HasAll(names, kRotvecNames);
}

PoseDemonstration SplitPose(const Demonstration& demo, const OrientationColumns& columns,
                            std::vector<std::string>* notes) {
  ValidateDemonstration(demo, 1);
  const std::vector<std::string>& names = demo.dof_names;
  std::vector<std::string> chosen = columns.names;
  if (chosen.empty()) {
    const bool q = HasAll(names, kQuatNames), r = HasAll(names, kRotvecNames);
    if (q && r)
      throw InputError(demo.source + ": both qw,qx,qy,qz and rx,ry,rz columns; name the orientation columns");
    if (!q && !r)
      throw InputError(demo.source + ": no orientation columns (expected qw,qx,qy,qz or rx,ry,rz, or named ones)");
    chosen = q ? kQuatNames : kRotvecNames;
  }
  if (chosen.size() != 3 && chosen.size() != 4)
    throw InputError(demo.source + ": " + std::to_string(chosen.size()) +
                     " orientation columns named; expected 3 (rotation vector) or 4 (quaternion w,x,y,z)");
  PoseDemonstration out;
  out.representation =
      chosen.size() == 4 ? OrientationRepresentation::kQuaternion : OrientationRepresentation::kRotationVector;
  out.orientation_names = chosen;
  std::vector<int> idx;
  for (const auto& n : chosen) {
    const int i = IndexOf(names, n);
    if (i < 0) throw InputError(demo.source + ": orientation column '" + n + "' not found");
    if (std::find(idx.begin(), idx.end(), i) != idx.end())
      throw InputError(demo.source + ": orientation column '" + n + "' named twice");
    idx.push_back(i);
  }
  const int K = demo.samples();
  // Positions: every other column, in input order.
  std::vector<int> pos;
  for (int j = 0; j < demo.dofs(); ++j)
    if (std::find(idx.begin(), idx.end(), j) == idx.end()) pos.push_back(j);
  out.positions.source = demo.source;
  out.positions.t = demo.t;
  out.positions.y.resize(K, static_cast<Eigen::Index>(pos.size()));
  for (size_t c = 0; c < pos.size(); ++c) {
    out.positions.dof_names.push_back(names[static_cast<size_t>(pos[c])]);
    out.positions.y.col(static_cast<Eigen::Index>(c)) = demo.y.col(pos[c]);
  }
  out.q.resize(K, 4);
  out.r.resize(K, 3);
  if (out.representation == OrientationRepresentation::kRotationVector) {
    for (int k = 0; k < K; ++k)
      for (int c = 0; c < 3; ++c) out.r(k, c) = demo.y(k, idx[static_cast<size_t>(c)]);
    out.flips = MakeRotationVectorsContinuous(out.r);
    for (int k = 0; k < K; ++k) out.q.row(k) = QuatExp(out.r.row(k).transpose()).transpose();
    MakeQuaternionSignsContinuous(out.q);  // exp of a continuous vector is continuous; kept for safety at 2 pi
  } else {
    for (int k = 0; k < K; ++k) {
      double v[4];
      for (int c = 0; c < 4; ++c) v[c] = demo.y(k, idx[static_cast<size_t>(c)]);
      const double n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
      if (!(std::abs(n - 1.0) <= columns.norm_tolerance)) {
        std::ostringstream os;
        os << demo.source << ": sample " << k + 1 << " (t = " << demo.t(k) << "): quaternion norm " << n
           << " is off unit by more than the tolerance " << columns.norm_tolerance;
        throw InputError(os.str());
      }
      if (n != 1.0) ++out.normalised;
      for (int c = 0; c < 4; ++c) out.q(k, c) = v[c] / n;
    }
    out.flips = MakeQuaternionSignsContinuous(out.q);
    for (int k = 0; k < K; ++k) out.r.row(k) = QuatLog(out.q.row(k).transpose()).transpose();
    MakeRotationVectorsContinuous(out.r);
  }
  if (notes && (out.flips > 0 || out.normalised > 0)) {
    std::ostringstream os;
    os << demo.source << ": orientation '" << chosen[0] << ".." << chosen.back() << "' ("
       << ToString(out.representation) << "): " << out.flips
       << (out.representation == OrientationRepresentation::kRotationVector ? " rotation-vector flip(s) at pi"
                                                                           : " quaternion sign change(s)")
       << " removed";
    if (out.normalised > 0) os << ", " << out.normalised << " sample(s) normalised";
    notes->push_back(os.str());
  }
  return out;
}

Demonstration WithContinuousOrientation(Demonstration demo, std::vector<std::string>* notes) {
  const std::vector<std::string>& names = demo.dof_names;
  const bool q = HasAll(names, kQuatNames), r = HasAll(names, kRotvecNames);
  if (q == r) return demo;  // none, or both (ambiguous: left to the model, which asks for names)
  const PoseDemonstration pd = SplitPose(demo, {}, notes);
  const std::vector<std::string>& cols = q ? kQuatNames : kRotvecNames;
  for (size_t c = 0; c < cols.size(); ++c)
    demo.y.col(IndexOf(names, cols[c])) = q ? pd.q.col(static_cast<Eigen::Index>(c)) : pd.r.col(static_cast<Eigen::Index>(c));
  return demo;
}

void EncodeOrientation(OrientationRepresentation rep, const Quat& q, const Quat& q_ref, const Eigen::Vector3d& r_ref,
                       double* out) {
  if (rep == OrientationRepresentation::kQuaternion) {
    const double s = q.dot(q_ref) < 0.0 ? -1.0 : 1.0;
    for (int c = 0; c < 4; ++c) out[c] = s * q(c);
    return;
  }
  const Eigen::Vector3d r = NearestRotationVector(QuatLog(q), r_ref);
  for (int c = 0; c < 3; ++c) out[c] = r(c);
}

Quat DecodeOrientation(OrientationRepresentation rep, const double* in, double tolerance, const char* what) {
  if (rep == OrientationRepresentation::kRotationVector) {
    const Eigen::Vector3d r(in[0], in[1], in[2]);
    if (!r.allFinite()) throw InputError(std::string(what) + ": rotation vector not finite");
    return QuatExp(r);
  }
  Quat q(in[0], in[1], in[2], in[3]);
  const double n = q.norm();
  if (!std::isfinite(n) || !(std::abs(n - 1.0) <= tolerance)) {
    std::ostringstream os;
    os << what << ": quaternion norm " << n << " is off unit by more than the tolerance " << tolerance;
    throw InputError(os.str());
  }
  return q / n;
}

int MakeOrientationContinuous(OrientationRepresentation rep, Eigen::Ref<Eigen::MatrixXd> y, int first) {
  if (rep == OrientationRepresentation::kQuaternion) return MakeQuaternionSignsContinuous(y.middleCols(first, 4));
  return MakeRotationVectorsContinuous(y.middleCols(first, 3));
}

}  // namespace revdmp
