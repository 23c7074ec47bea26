// The derivatives of a reversible DMP's path x(sigma) with respect to its
// phase time sigma (docs/formulation.md §12.1, §12.8): along the path
// dx/dsigma = F(x; d) (d = sign lambda), so
//   x'   = F,
//   x''  = J F                   (J = dF/dx),
//   x''' = F''[F, F] + J J F     (the directional derivative of J F along F).
// The third derivative is what a jerk limit needs
// (j = mu_ddot ybar' + 3 mu mu_dot ybar'' + mu^3 ybar'''). It is computed
// exactly (to rounding) by the model's own templated equations
// (rdmp_kernel::Derivatives<T>) in a second-order Taylor scalar: F is
// evaluated on the curve x(e) = x + e F + e^2 / 2 J F, whose value, first and
// second e-derivatives at e = 0 are F, J F and F''[F, F] + J J F.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "revdmp/rdmp.hpp"

namespace revdmp {

/// A truncated Taylor polynomial of degree two in one variable e: the value
/// v and the derivatives d1 = dv/de, d2 = d^2 v/de^2 at e = 0. Arithmetic
/// and the elementary functions the model's equations use propagate all
/// three exactly (chain rule to second order).
struct Taylor2 {
  double v = 0.0, d1 = 0.0, d2 = 0.0;
  Taylor2() = default;
  Taylor2(double value) : v(value) {}  // NOLINT: a constant (implicit, as the kernel's T(double))
  Taylor2(double value, double first, double second) : v(value), d1(first), d2(second) {}
  Taylor2& operator+=(const Taylor2& b) { v += b.v; d1 += b.d1; d2 += b.d2; return *this; }
  Taylor2& operator-=(const Taylor2& b) { v -= b.v; d1 -= b.d1; d2 -= b.d2; return *this; }
  Taylor2& operator*=(const Taylor2& b);
  Taylor2& operator/=(const Taylor2& b);
};
Taylor2 operator-(const Taylor2& a);
Taylor2 operator+(const Taylor2& a, const Taylor2& b);
Taylor2 operator-(const Taylor2& a, const Taylor2& b);
Taylor2 operator*(const Taylor2& a, const Taylor2& b);
Taylor2 operator/(const Taylor2& a, const Taylor2& b);
inline bool operator<(const Taylor2& a, const Taylor2& b) { return a.v < b.v; }
inline bool operator>(const Taylor2& a, const Taylor2& b) { return a.v > b.v; }
inline bool operator<=(const Taylor2& a, const Taylor2& b) { return a.v <= b.v; }
inline bool operator>=(const Taylor2& a, const Taylor2& b) { return a.v >= b.v; }
Taylor2 exp(const Taylor2& a);
Taylor2 expm1(const Taylor2& a);
Taylor2 log(const Taylor2& a);
Taylor2 log1p(const Taylor2& a);
Taylor2 sinh(const Taylor2& a);
Taylor2 tanh(const Taylor2& a);
Taylor2 sqrt(const Taylor2& a);
Taylor2 pow(const Taylor2& a, const Taylor2& b);

/// |ybar'''| per DOF over the middle 90 % of a path's rows (`states`: rows
/// of phase state and positions, e.g. PathGeometry::state), in direction
/// `dir` (+1 forward, -1 backward): the reference of jerk limits given as
/// fractions of the peak (`revdmp profile --jmax P%`).
Eigen::VectorXd PathJerkPeak(const RdmpSystem& system, const Eigen::MatrixXd& states, double dir);

/// ybar', ybar'', ybar''' of an RdmpSystem's path (its start, goal and the
/// model as they are when At() is called). Allocation-free after
/// construction.
class PathDerivatives {
 public:
  /// The system must outlive this object.
  explicit PathDerivatives(const RdmpSystem& system);
  /// At state x (phase state, positions) in direction d = +1 / -1: the
  /// derivatives of the positions (D values each); a pointer may be null.
  void At(double direction, const ConstVecRef& x, double* dy, double* ddy, double* dddy);

 private:
  // F on the curve x + e c1 + e^2 / 2 c2 (c1, c2 may be null: zero).
  void Evaluate(double direction, const ConstVecRef& x, const double* c1, const double* c2);
  const RdmpSystem& system_;
  int D_;
  std::vector<Taylor2> centres_, widths_, wf_, wr_, phi_, xs_, xd_;
  std::vector<DofMap> maps_;
  std::vector<double> f_, jf_;
};

}  // namespace revdmp
