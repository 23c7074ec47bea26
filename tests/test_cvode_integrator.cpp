// Tests of the CVODE adapter (solvers/revdmp/solvers/cvode_integrator.hpp).
//
// Tolerances. CVODE controls the *local* error of each step to
// rtol*|x_i| + atol_i (weighted RMS norm). The *global* error at an output is
// the accumulation of the local errors propagated by the ODE; for the
// problems here (decaying, stable or merely oscillating over a few periods)
// it stays within a small multiple of the tolerance. We allow
//   kGlobalErrorFactor = 100
// i.e. |x - x_exact| <= 100 * (rtol*|x_exact| + atol): two orders of magnitude
// of headroom for error accumulation over O(100-1000) steps and for CVODE's
// error estimate being an estimate, yet still three to four orders of
// magnitude below what a wrong method order, a wrong Jacobian sign or a
// missed restart would produce at these tolerances. The measured worst case
// is BDF on the exponential decay at rtol = 1e-10 (ratio ~62): the pointwise
// *relative* error of a decaying solution accumulates roughly linearly with
// the number of steps (~440 there). The printed "[...]" lines report the
// measured ratios and statistics.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <cstring>
#include <iostream>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "revdmp/solvers/cvode_integrator.hpp"

namespace revdmp {
namespace {

using Method = CvodeOptions::Method;

// gmock is not linked: a substring assertion with a readable failure.
::testing::AssertionResult Contains(const std::string& text, const std::string& part) {
  if (text.find(part) != std::string::npos) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "\"" << text << "\" does not contain \"" << part
                                       << "\"";
}

constexpr double kGlobalErrorFactor = 100.0;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

CvodeOptions MakeOptions(Method method, double rtol, double atol) {
  CvodeOptions o;
  o.method = method;
  o.rtol = rtol;
  o.atol = atol;
  return o;
}

// ---------------------------------------------------------------------------
// Test systems.

// x' = -k x, x(t) = x0 exp(-k (t - t0)). Counts Derivatives() calls.
class Decay : public OdeSystem {
 public:
  explicit Decay(double k, bool with_jacobian = true) : k_(k), with_jacobian_(with_jacobian) {}
  int state_size() const override { return 1; }
  void Derivatives(double, const ConstVecRef& x, VecRef xdot) override {
    ++calls;
    xdot[0] = -k_ * x[0];
  }
  bool HasJacobian() const override { return with_jacobian_; }
  void Jacobian(double, const ConstVecRef&, MatRef J) override { J(0, 0) = -k_; }
  void set_k(double k) { k_ = k; }
  long calls = 0;

 private:
  double k_;
  bool with_jacobian_;
};

// Stiff scalar: x' = -a (x - cos t), x(0) = 0, a = 1000. Exact solution
//   x = A cos t + B sin t - A exp(-a t),  A = a^2/(1+a^2), B = a/(1+a^2).
class StiffCosine : public OdeSystem {
 public:
  static constexpr double kA = 1000.0;
  int state_size() const override { return 1; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override {
    xdot[0] = -kA * (x[0] - std::cos(t));
  }
  bool HasJacobian() const override { return true; }
  void Jacobian(double, const ConstVecRef&, MatRef J) override { J(0, 0) = -kA; }
  static double Exact(double t) {
    const double a2 = kA * kA;
    const double A = a2 / (1 + a2), B = kA / (1 + a2);
    return A * std::cos(t) + B * std::sin(t) - A * std::exp(-kA * t);
  }
};

// Robertson chemical kinetics (stiff, 3 states, non-symmetric Jacobian).
class Robertson : public OdeSystem {
 public:
  int state_size() const override { return 3; }
  void Derivatives(double, const ConstVecRef& y, VecRef f) override {
    f[0] = -0.04 * y[0] + 1e4 * y[1] * y[2];
    f[2] = 3e7 * y[1] * y[1];
    f[1] = -f[0] - f[2];
  }
  bool HasJacobian() const override { return true; }
  void Jacobian(double, const ConstVecRef& y, MatRef J) override {
    J(0, 0) = -0.04;
    J(0, 1) = 1e4 * y[2];
    J(0, 2) = 1e4 * y[1];
    J(2, 0) = 0.0;
    J(2, 1) = 6e7 * y[1];
    J(2, 2) = 0.0;
    J(1, 0) = 0.04;
    J(1, 1) = -1e4 * y[2] - 6e7 * y[1];
    J(1, 2) = -1e4 * y[1];
  }
  // y2 stays ~1e-5: its absolute tolerance must be smaller.
  void StateScale(VecRef s) const override { s << 1.0, 1e-4, 1.0; }
};

// Kinked RHS: x' = 1 for x < 1, x' = 2x for x >= 1; root function x - 1.
// x(0) = 0: x = t on [0, 1], x = exp(2 (t - 1)) after the kink at t = 1.
class Kink : public OdeSystem {
 public:
  int state_size() const override { return 1; }
  void Derivatives(double, const ConstVecRef& x, VecRef xdot) override {
    xdot[0] = x[0] < 1.0 ? 1.0 : 2.0 * x[0];
  }
  bool HasJacobian() const override { return true; }
  void Jacobian(double, const ConstVecRef& x, MatRef J) override {
    J(0, 0) = x[0] < 1.0 ? 0.0 : 2.0;
  }
  int num_roots() const override { return 1; }
  void Roots(double, const ConstVecRef& x, VecRef g) override { g[0] = x[0] - 1.0; }
  static double Exact(double t) { return t <= 1.0 ? t : std::exp(2.0 * (t - 1.0)); }
};

// Chattering: x' = -1 for x > 0, +1 for x <= 0; root x. Sliding on x = 0.
class Chatter : public OdeSystem {
 public:
  int state_size() const override { return 1; }
  void Derivatives(double, const ConstVecRef& x, VecRef xdot) override {
    xdot[0] = x[0] > 0.0 ? -1.0 : 1.0;
  }
  int num_roots() const override { return 1; }
  void Roots(double, const ConstVecRef& x, VecRef g) override { g[0] = x[0]; }
};

// Harmonic oscillator q'' = -w^2 q, state (q, v); q = cos(w t), v = -w sin(w t).
class Oscillator : public OdeSystem {
 public:
  explicit Oscillator(double w) : w_(w) {}
  int state_size() const override { return 2; }
  void Derivatives(double, const ConstVecRef& x, VecRef xdot) override {
    xdot[0] = x[1];
    xdot[1] = -w_ * w_ * x[0];
  }
  bool HasJacobian() const override { return true; }
  void Jacobian(double, const ConstVecRef&, MatRef J) override {
    J << 0.0, 1.0, -w_ * w_, 0.0;
  }
  void StateScale(VecRef s) const override { s << 1.0, w_; }
  double w() const { return w_; }

 private:
  double w_;
};

// x' = -x until t_bad, then NaN (or +inf).
class NonFiniteAfter : public OdeSystem {
 public:
  NonFiniteAfter(double t_bad, double bad_value) : t_bad_(t_bad), bad_(bad_value) {}
  int state_size() const override { return 2; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override {
    xdot[0] = -x[0];
    xdot[1] = t < t_bad_ ? -x[1] : bad_;
  }

 private:
  double t_bad_, bad_;
};

struct SystemFailure : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// x' = -x; throws SystemFailure from the selected callback once t > 0.3.
class Throwing : public OdeSystem {
 public:
  enum class Where { kDerivatives, kJacobian, kRoots };
  explicit Throwing(Where where) : where_(where) {}
  int state_size() const override { return 1; }
  void Derivatives(double t, const ConstVecRef& x, VecRef xdot) override {
    if (where_ == Where::kDerivatives && t > 0.3) throw SystemFailure("derivatives exploded");
    xdot[0] = -x[0];
  }
  bool HasJacobian() const override { return true; }
  void Jacobian(double t, const ConstVecRef&, MatRef J) override {
    if (where_ == Where::kJacobian && t > 0.3) throw SystemFailure("jacobian exploded");
    J(0, 0) = -1.0;
  }
  int num_roots() const override { return where_ == Where::kRoots ? 1 : 0; }
  void Roots(double t, const ConstVecRef& x, VecRef g) override {
    if (t > 0.3) throw SystemFailure("roots exploded");
    g[0] = x[0] + 10.0;
  }

 private:
  Where where_;
};

// x' = x; CheckState rejects |x| > 2 (a "finite escape").
class Growth : public OdeSystem {
 public:
  int state_size() const override { return 1; }
  void Derivatives(double, const ConstVecRef& x, VecRef xdot) override { xdot[0] = x[0]; }
  std::string CheckState(double t, const ConstVecRef& x) const override {
    if (std::abs(x[0]) > 2.0) return "finite escape: |x| > 2 at t = " + std::to_string(t);
    return {};
  }
};

double MaxDecayError(Method method, double rtol, double atol, double* max_allowed) {
  const double k = 2.0;
  Decay sys(k);
  CvodeIntegrator integ(MakeOptions(method, rtol, atol));
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  double max_err = 0.0;
  double max_ratio = 0.0;  // err / (rtol*|x| + atol)
  for (int i = 1; i <= 50; ++i) {
    const double t = 0.1 * i;  // up to t = 5: x from 1 down to exp(-10) = 4.5e-5
    IntegratorStatus st = integ.IntegrateTo(t, x);
    EXPECT_TRUE(st.ok) << st.message;
    const double exact = std::exp(-k * t);
    const double err = std::abs(x[0] - exact);
    max_err = std::max(max_err, err);
    max_ratio = std::max(max_ratio, err / (rtol * std::abs(exact) + atol));
  }
  EXPECT_LE(max_ratio, kGlobalErrorFactor)
      << CvodeOptions::ToString(method) << " rtol=" << rtol << " " << integ.StatsReport();
  if (max_allowed != nullptr) *max_allowed = max_ratio;
  std::cout << "[decay] " << integ.StatsReport() << " rtol=" << rtol << " max_err=" << max_err
            << " max_err/tol=" << max_ratio << "\n";
  return max_err;
}

// ---------------------------------------------------------------------------
// Accuracy.

class CvodeMethodTest : public ::testing::TestWithParam<Method> {};

TEST_P(CvodeMethodTest, ExponentialDecayErrorScalesWithTolerance) {
  // atol = 1e-3 rtol so that the relative tolerance governs (|x| >= 4.5e-5).
  const double err_loose = MaxDecayError(GetParam(), 1e-6, 1e-9, nullptr);
  const double err_tight = MaxDecayError(GetParam(), 1e-10, 1e-13, nullptr);
  // Four decades of tolerance must buy at least two decades of accuracy
  // (CVODE is roughly tolerance-proportional; this leaves ample slack).
  EXPECT_LT(err_tight, 1e-2 * err_loose);
  EXPECT_GT(err_loose, 0.0);
}

TEST_P(CvodeMethodTest, ManyOutputsMatchOneOutput) {
  // CV_NORMAL interpolates at each output; the step sequence is (up to the
  // initial-step estimate, which depends on t_out) independent of the outputs.
  const double rtol = 1e-9, atol = 1e-12, T = 10.0;
  Oscillator sys(2.0);
  Eigen::VectorXd x0(2), x_many(2), x_one(2);
  x0 << 1.0, 0.0;
  CvodeIntegrator many(MakeOptions(GetParam(), rtol, atol));
  many.Reset(sys, 0.0, x0);
  for (int i = 1; i <= 1000; ++i) {
    ASSERT_TRUE(many.IntegrateTo(T * i / 1000.0, x_many).ok);
  }
  CvodeIntegrator one(MakeOptions(GetParam(), rtol, atol));
  one.Reset(sys, 0.0, x0);
  ASSERT_TRUE(one.IntegrateTo(T, x_one).ok);
  EXPECT_DOUBLE_EQ(many.time(), T);
  const double tol = kGlobalErrorFactor * (rtol * 2.0 + atol * 2.0);  // |q|,|v|/w <= 1
  EXPECT_NEAR(x_many[0], x_one[0], tol);
  EXPECT_NEAR(x_many[1], x_one[1], tol);
  EXPECT_NEAR(x_one[0], std::cos(2.0 * T), tol);
  EXPECT_NEAR(x_one[1], -2.0 * std::sin(2.0 * T), 2.0 * tol);
}

TEST_P(CvodeMethodTest, RhsEvaluationsCountEveryDerivativesCall) {
  for (bool analytic : {true, false}) {
    Decay sys(3.0, analytic);
    CvodeIntegrator integ(MakeOptions(GetParam(), 1e-8, 1e-10));
    Eigen::VectorXd x0(1), x(1);
    x0 << 1.0;
    integ.Reset(sys, 0.0, x0);
    ASSERT_TRUE(integ.IntegrateTo(1.0, x).ok);
    integ.NotifyDiscontinuity();  // counters survive CVodeReInit
    ASSERT_TRUE(integ.IntegrateTo(2.0, x).ok);
    EXPECT_EQ(integ.stats().rhs_evaluations, sys.calls) << "analytic=" << analytic;
    EXPECT_GT(integ.stats().steps, 0);
    EXPECT_EQ(integ.stats().restarts, 1);
    EXPECT_GT(integ.stats().last_step, 0.0);
    if (GetParam() == Method::kBdf) {
      EXPECT_GT(integ.stats().jacobian_evaluations, 0);
    } else {
      EXPECT_EQ(integ.stats().jacobian_evaluations, 0);
    }
  }
}

TEST_P(CvodeMethodTest, NotifyDiscontinuityGivesPiecewiseSolution) {
  // k = 1 on [0, 1], k = 3 afterwards: x = e^-t, then e^-1 e^{-3 (t - 1)}.
  const double rtol = 1e-9, atol = 1e-12;
  Decay sys(1.0);
  CvodeIntegrator integ(MakeOptions(GetParam(), rtol, atol));
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(1.0, x).ok);
  EXPECT_NEAR(x[0], std::exp(-1.0), kGlobalErrorFactor * (rtol * x[0] + atol));
  sys.set_k(3.0);
  integ.NotifyDiscontinuity();
  EXPECT_EQ(integ.stats().restarts, 1);
  for (double t : {1.5, 2.0, 3.0}) {
    ASSERT_TRUE(integ.IntegrateTo(t, x).ok);
    const double exact = std::exp(-1.0) * std::exp(-3.0 * (t - 1.0));
    EXPECT_NEAR(x[0], exact, kGlobalErrorFactor * (rtol * exact + atol)) << "t=" << t;
  }

  // Without the notification CVODE has already stepped past t = 1 with k = 1
  // and its history is that of k = 1: the result is off by far more than
  // the tolerance, or CVODE fails its error test repeatedly (BDF). Measured,
  // not asserted.
  Decay sys2(1.0);
  CvodeIntegrator integ2(MakeOptions(GetParam(), rtol, atol));
  integ2.Reset(sys2, 0.0, x0);
  ASSERT_TRUE(integ2.IntegrateTo(1.0, x).ok);
  sys2.set_k(3.0);
  IntegratorStatus st = integ2.IntegrateTo(3.0, x);
  const double exact = std::exp(-1.0) * std::exp(-6.0);
  std::cout << "[notify] " << integ2.name() << " without NotifyDiscontinuity: "
            << (st.ok ? "relative error at t=3 = " + std::to_string(std::abs(x[0] - exact) / exact)
                      : st.message)
            << "\n";
}

TEST_P(CvodeMethodTest, NonFiniteRhsIsAFailureNotACrash) {
  for (double bad : {kNaN, std::numeric_limits<double>::infinity()}) {
    NonFiniteAfter sys(0.5, bad);
    CvodeIntegrator integ(MakeOptions(GetParam(), 1e-8, 1e-10));
    Eigen::VectorXd x0(2), x(2);
    x0 << 1.0, 1.0;
    integ.Reset(sys, 0.0, x0);
    ASSERT_TRUE(integ.IntegrateTo(0.4, x).ok);
    x.setConstant(-7.0);
    IntegratorStatus st = integ.IntegrateTo(1.0, x);
    ASSERT_FALSE(st.ok);
    EXPECT_TRUE(Contains(st.message, "not finite"));
    EXPECT_TRUE(Contains(st.message, "component 1"));
    EXPECT_TRUE(Contains(st.message, "CVODE failed at t = "));
    // BDF/Newton reports the unrecoverable RHS failure as such; the
    // fixed-point solver (Adams) reports RHS failures as convergence failures.
    EXPECT_TRUE(Contains(st.message, GetParam() == Method::kBdf ? "CV_RHSFUNC_FAIL"
                                                                : "CV_CONV_FAILURE"));
    // The adapter stops CVODE once its step falls below round-off instead of
    // letting it creep towards t = 0.5 until max_num_steps (100000) is spent.
    EXPECT_LT(integ.stats().steps, 1000);
    // CVODE cannot get past the point where the RHS turns non-finite.
    EXPECT_GE(integ.time(), 0.4);
    EXPECT_LE(integ.time(), 0.5);
    EXPECT_TRUE(Contains(st.message, "t = 0.5"));  // the non-finite evaluation time
    EXPECT_EQ(x[0], -7.0);                          // x untouched on failure
    std::cout << "[nonfinite] " << st.message << "\n";

    IntegratorStatus again = integ.IntegrateTo(1.0, x);
    EXPECT_FALSE(again.ok);
    EXPECT_TRUE(Contains(again.message, "failed state; call Reset"));

    integ.Reset(sys, 0.0, x0);  // usable again
    ASSERT_TRUE(integ.IntegrateTo(0.3, x).ok);
    EXPECT_NEAR(x[0], std::exp(-0.3), 1e-6);
  }
}

TEST_P(CvodeMethodTest, NonFiniteRhsAtTheFirstCall) {
  NonFiniteAfter sys(-1.0, kNaN);
  CvodeIntegrator integ(MakeOptions(GetParam(), 1e-8, 1e-10));
  Eigen::VectorXd x0(2), x(2);
  x0 << 1.0, 1.0;
  integ.Reset(sys, 0.0, x0);
  IntegratorStatus st = integ.IntegrateTo(1.0, x);
  ASSERT_FALSE(st.ok);
  EXPECT_TRUE(Contains(st.message, "CV_FIRST_RHSFUNC_ERR"));
  EXPECT_TRUE(Contains(st.message, "right-hand side not finite (NaN/inf) at t = 0, component 1"));
}

TEST_P(CvodeMethodTest, ExceptionInDerivativesPropagatesWithItsType) {
  Throwing sys(Throwing::Where::kDerivatives);
  CvodeIntegrator integ(MakeOptions(GetParam(), 1e-8, 1e-10));
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(0.2, x).ok);
  try {
    (void)integ.IntegrateTo(1.0, x);
    FAIL() << "expected SystemFailure";
  } catch (const SystemFailure& e) {
    EXPECT_STREQ(e.what(), "derivatives exploded");
  }
  EXPECT_TRUE(Contains(integ.IntegrateTo(1.0, x).message, "failed state"));
  integ.Reset(sys, 0.0, x0);
  EXPECT_TRUE(integ.IntegrateTo(0.25, x).ok);
}

TEST_P(CvodeMethodTest, ExceptionInRootsPropagates) {
  Throwing sys(Throwing::Where::kRoots);
  CvodeIntegrator integ(MakeOptions(GetParam(), 1e-8, 1e-10));
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  EXPECT_THROW((void)integ.IntegrateTo(1.0, x), SystemFailure);
}

TEST_P(CvodeMethodTest, TooMuchWork) {
  Oscillator sys(10.0);
  CvodeOptions o = MakeOptions(GetParam(), 1e-8, 1e-10);
  o.max_num_steps = 10;
  CvodeIntegrator integ(o);
  Eigen::VectorXd x0(2), x(2);
  x0 << 1.0, 0.0;
  integ.Reset(sys, 0.0, x0);
  IntegratorStatus st = integ.IntegrateTo(100.0, x);
  ASSERT_FALSE(st.ok);
  EXPECT_TRUE(Contains(st.message, "CV_TOO_MUCH_WORK"));
  EXPECT_TRUE(Contains(st.message, "max_num_steps = 10"));
  EXPECT_EQ(integ.stats().steps, 10);
  EXPECT_GT(integ.time(), 0.0);
  EXPECT_LT(integ.time(), 100.0);
  std::cout << "[too much work] " << st.message << "\n";
}

// x' = 1e9 * w(t) with w a hash of the bits of t into [-1, 1]: a function
// of t alone (the corrector converges at once), but rough at every scale.
// From a first step of 0.1, the local error estimate
// (~ h * 1e9) stays far above the tolerance over the 7 step reductions CVODE
// allows one step (each at most 10x), so its error test fails every time.
class NoisyRhs : public OdeSystem {
 public:
  int state_size() const override { return 1; }
  void Derivatives(double t, const ConstVecRef&, VecRef xdot) override {
    unsigned long long z;
    std::memcpy(&z, &t, sizeof z);
    z += 0x9e3779b97f4a7c15ull;  // splitmix64
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    z ^= z >> 31;
    xdot[0] = 1e9 * (static_cast<double>(z >> 11) / 4503599627370496.0 - 1.0);
  }
  bool HasJacobian() const override { return true; }
  void Jacobian(double, const ConstVecRef&, MatRef J) override { J(0, 0) = 0.0; }
};

// Repeated error-test failures end the call with CVODE's own cause, not a
// hang or a wrong result.
TEST_P(CvodeMethodTest, RepeatedErrorTestFailuresAreAFailureNamingTheCause) {
  NoisyRhs sys;
  CvodeOptions o = MakeOptions(GetParam(), 1e-8, 1e-12);
  o.initial_step = 0.1;
  CvodeIntegrator integ(o);
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 1.0, x0);
  x.setConstant(-7.0);
  IntegratorStatus st = integ.IntegrateTo(2.0, x);
  ASSERT_FALSE(st.ok);
  std::cout << "[error test] " << st.message << "\n";
  EXPECT_TRUE(Contains(st.message, "CVODE failed at t = "));
  EXPECT_TRUE(Contains(st.message, "CV_ERR_FAILURE"));
  EXPECT_EQ(x[0], -7.0);  // x untouched on failure
  EXPECT_LT(integ.time(), 1.0 + 1e-6);
}

TEST_P(CvodeMethodTest, KinkIsLocatedAndRestarted) {
  const double rtol = 1e-8, atol = 1e-12;
  Kink sys;
  CvodeIntegrator integ(MakeOptions(GetParam(), rtol, atol));
  Eigen::VectorXd x0(1), x(1);
  x0 << 0.0;
  integ.Reset(sys, 0.0, x0);
  double max_ratio = 0.0;
  for (int i = 1; i <= 20; ++i) {
    const double t = 0.1 * i;
    IntegratorStatus st = integ.IntegrateTo(t, x);
    ASSERT_TRUE(st.ok) << st.message;
    const double exact = Kink::Exact(t);
    max_ratio = std::max(max_ratio, std::abs(x[0] - exact) / (rtol * exact + atol));
  }
  EXPECT_LE(max_ratio, kGlobalErrorFactor);
  EXPECT_EQ(integ.stats().root_returns, 1);
  EXPECT_EQ(integ.stats().restarts, 1);
  // The kink is at t = 1; CVODE's root is located on the (tolerance-accurate)
  // interpolant, so its time is accurate to the same relative level.
  EXPECT_NEAR(integ.last_root_time(), 1.0, kGlobalErrorFactor * rtol);
  std::cout << "[kink] with roots:    " << integ.StatsReport() << " max_err/tol=" << max_ratio
            << " root_time-1=" << integ.last_root_time() - 1.0 << "\n";

  CvodeOptions o = MakeOptions(GetParam(), rtol, atol);
  o.stop_at_roots = false;
  CvodeIntegrator blind(o);
  blind.Reset(sys, 0.0, x0);
  ASSERT_TRUE(blind.IntegrateTo(2.0, x).ok);
  EXPECT_EQ(blind.stats().root_returns, 0);
  EXPECT_TRUE(std::isnan(blind.last_root_time()));
  std::cout << "[kink] without roots: " << blind.StatsReport()
            << " err/tol at t=2: " << std::abs(x[0] - Kink::Exact(2.0)) / (rtol * Kink::Exact(2.0))
            << "\n";
}

TEST_P(CvodeMethodTest, ManyKinksAndMaxRootRestarts) {
  // x' = -x with a root function sin(10 pi t): a "kink" every 0.1 s.
  struct Ticks : Decay {
    Ticks() : Decay(1.0) {}
    int num_roots() const override { return 1; }
    void Roots(double t, const ConstVecRef&, VecRef g) override { g[0] = std::sin(10 * M_PI * t); }
  } sys;
  const double rtol = 1e-8, atol = 1e-12;
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  CvodeOptions o = MakeOptions(GetParam(), rtol, atol);
  o.max_root_restarts = 50;  // per IntegrateTo call
  CvodeIntegrator integ(o);
  integ.Reset(sys, 0.0, x0);
  for (int i = 1; i <= 9; ++i) {  // 10 roots per call: within the guard
    IntegratorStatus st = integ.IntegrateTo(i, x);
    ASSERT_TRUE(st.ok) << st.message;
  }
  ASSERT_TRUE(integ.IntegrateTo(9.95, x).ok);
  EXPECT_EQ(integ.stats().root_returns, 99);  // t = 0.1, ..., 9.9
  EXPECT_EQ(integ.stats().restarts, 99);
  EXPECT_NEAR(integ.last_root_time(), 9.9, 1e-9);
  EXPECT_NEAR(x[0], std::exp(-9.95), kGlobalErrorFactor * (rtol * std::exp(-9.95) + atol));
  std::cout << "[ticks] " << integ.StatsReport() << "\n";

  integ.Reset(sys, 0.0, x0);
  IntegratorStatus st = integ.IntegrateTo(9.95, x);  // 99 roots in one call
  ASSERT_FALSE(st.ok);
  EXPECT_TRUE(Contains(st.message, "more than max_root_restarts = 50"));
  EXPECT_EQ(integ.stats().root_returns, 51);
  EXPECT_NEAR(integ.time(), 5.1, 1e-9);
  EXPECT_TRUE(Contains(integ.IntegrateTo(9.95, x).message, "failed state"));
}

TEST_P(CvodeMethodTest, SlidingModeIsAFailureNotAHang) {
  // x' = -1 for x > 0, +1 for x <= 0 (root x): once x reaches 0 at t = 1 no
  // step can cross it (the implicit corrector has no solution on either
  // side), so no root is ever returned; CVODE shrinks the step and runs out
  // of steps. Sliding modes are not supported; this only checks the failure
  // is reported.
  Chatter sys;
  CvodeOptions o = MakeOptions(GetParam(), 1e-8, 1e-10);
  o.max_num_steps = 2000;
  CvodeIntegrator integ(o);
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  IntegratorStatus st = integ.IntegrateTo(3.0, x);
  ASSERT_FALSE(st.ok);
  EXPECT_NEAR(integ.time(), 1.0, 1e-3);
  std::cout << "[sliding] " << st.message << "\n";
}

INSTANTIATE_TEST_SUITE_P(BdfAndAdams, CvodeMethodTest,
                         ::testing::Values(Method::kBdf, Method::kAdams),
                         [](const ::testing::TestParamInfo<Method>& info) {
                           return CvodeOptions::ToString(info.param);
                         });

// ---------------------------------------------------------------------------
// Stiffness.

TEST(CvodeIntegrator, StiffProblemBdfTakesFarFewerStepsThanAdams) {
  const double rtol = 1e-6, atol = 1e-9, T = 10.0;
  StiffCosine sys;
  Eigen::VectorXd x0(1), x(1);
  x0 << 0.0;
  IntegratorStats stats[2];
  int m = 0;
  for (Method method : {Method::kBdf, Method::kAdams}) {
    CvodeIntegrator integ(MakeOptions(method, rtol, atol));
    integ.Reset(sys, 0.0, x0);
    for (int i = 1; i <= 10; ++i) {
      const double t = T * i / 10;
      IntegratorStatus st = integ.IntegrateTo(t, x);
      ASSERT_TRUE(st.ok) << st.message;
      const double exact = StiffCosine::Exact(t);
      EXPECT_NEAR(x[0], exact, kGlobalErrorFactor * (rtol * std::abs(exact) + atol))
          << integ.name() << " t=" << t;
    }
    stats[m++] = integ.stats();
    std::cout << "[stiff x'=-1000(x-cos t), T=10] " << integ.StatsReport() << "\n";
  }
  const IntegratorStats& bdf = stats[0];
  const IntegratorStats& adams = stats[1];
  EXPECT_GT(bdf.jacobian_evaluations, 0);
  EXPECT_EQ(adams.jacobian_evaluations, 0);
  // Adams' step is bounded by its stability region, |h a| = O(1) with
  // a = 1000, i.e. thousands of steps on [0, 10]; BDF (A(alpha)-stable) is
  // limited only by the accuracy of the smooth cos t solution: a few hundred.
  // A factor 10 is far below the measured ratio (see the printed stats).
  EXPECT_LT(10 * bdf.steps, adams.steps);
  EXPECT_LT(10 * bdf.rhs_evaluations, adams.rhs_evaluations);
}

TEST(CvodeIntegrator, RobertsonAnalyticJacobianAgreesWithDifferenceQuotient) {
  const double rtol = 1e-8, atol = 1e-10, T = 40.0;
  Robertson sys;
  Eigen::VectorXd x0(3);
  x0 << 1.0, 0.0, 0.0;
  Eigen::VectorXd x[2] = {Eigen::VectorXd(3), Eigen::VectorXd(3)};
  IntegratorStats stats[2];
  for (int analytic = 0; analytic < 2; ++analytic) {
    CvodeOptions o = MakeOptions(Method::kBdf, rtol, atol);
    o.use_analytic_jacobian = analytic == 1;
    CvodeIntegrator integ(o);
    integ.Reset(sys, 0.0, x0);
    IntegratorStatus st = integ.IntegrateTo(T, x[analytic]);
    ASSERT_TRUE(st.ok) << st.message;
    stats[analytic] = integ.stats();
    std::cout << "[robertson T=40] analytic=" << analytic << " " << integ.StatsReport() << "\n";
  }
  // Reference (CVODE's cvRoberts_dns example and the literature):
  // y(40) = (0.7158270687, 9.185534764e-6, 0.2841637457).
  for (int a = 0; a < 2; ++a) {
    EXPECT_NEAR(x[a][0], 0.7158270687, 1e-7);
    EXPECT_NEAR(x[a][1], 9.185534764e-6, 1e-11);
    EXPECT_NEAR(x[a][2], 0.2841637457, 1e-7);
    EXPECT_NEAR(x[a].sum(), 1.0, 1e-9);  // mass conservation (linear invariant)
  }
  EXPECT_GT(stats[1].jacobian_evaluations, 0);
  // A correct analytic Jacobian behaves like the difference quotient: same
  // steps within 25 %. A transposed or wrong Jacobian degrades Newton and
  // blows up the iteration and failure counts.
  EXPECT_NEAR(static_cast<double>(stats[1].steps), static_cast<double>(stats[0].steps),
              0.25 * stats[0].steps);
  EXPECT_LE(stats[1].nonlinear_convergence_failures,
            stats[0].nonlinear_convergence_failures + 5);
  // The difference quotient costs n extra RHS evaluations per Jacobian.
  EXPECT_LT(stats[1].rhs_evaluations, stats[0].rhs_evaluations);
}

TEST(CvodeIntegrator, ExceptionInJacobianPropagates) {
  Throwing sys(Throwing::Where::kJacobian);
  CvodeIntegrator integ(MakeOptions(Method::kBdf, 1e-8, 1e-10));
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  EXPECT_THROW((void)integ.IntegrateTo(5.0, x), SystemFailure);
  EXPECT_FALSE(integ.IntegrateTo(5.0, x).ok);
}

// ---------------------------------------------------------------------------
// Misuse and checks.

TEST(CvodeIntegrator, CheckStateFailurePropagates) {
  Growth sys;
  CvodeIntegrator integ;
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(0.5, x).ok);  // e^0.5 = 1.65
  IntegratorStatus st = integ.IntegrateTo(1.0, x);  // e = 2.72
  ASSERT_FALSE(st.ok);
  EXPECT_TRUE(Contains(st.message, "finite escape: |x| > 2"));
  EXPECT_TRUE(Contains(integ.IntegrateTo(1.5, x).message, "failed state"));
}

TEST(CvodeIntegrator, MisuseThrows) {
  Decay sys(1.0);
  CvodeIntegrator integ;
  Eigen::VectorXd x0(1), x(1), x3(3);
  x0 << 1.0;
  EXPECT_THROW((void)integ.IntegrateTo(1.0, x), std::invalid_argument);  // before Reset
  EXPECT_THROW(integ.NotifyDiscontinuity(), std::invalid_argument);
  try {
    integ.Reset(sys, 0.0, x3);
    FAIL() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(Contains(e.what(), "expected 1, got 3"));
  }
  Eigen::VectorXd bad(1);
  bad << kNaN;
  EXPECT_THROW(integ.Reset(sys, 0.0, bad), std::invalid_argument);
  EXPECT_THROW(integ.Reset(sys, kNaN, x0), std::invalid_argument);

  integ.Reset(sys, 1.0, x0);
  EXPECT_DOUBLE_EQ(integ.time(), 1.0);
  ASSERT_TRUE(integ.IntegrateTo(2.0, x).ok);
  try {
    (void)integ.IntegrateTo(1.5, x);
    FAIL() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(Contains(e.what(), "before the current time"));
  }
  try {
    (void)integ.IntegrateTo(3.0, x3);
    FAIL() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_TRUE(Contains(e.what(), "expected 1, got 3"));
  }
  EXPECT_THROW((void)integ.IntegrateTo(kNaN, x), std::invalid_argument);
  // Misuse leaves the integrator usable.
  EXPECT_TRUE(integ.IntegrateTo(3.0, x).ok);
}

TEST(CvodeIntegrator, OutputAtCurrentTimeAndWithinRoundoff) {
  Decay sys(1.0);
  CvodeIntegrator integ;
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 1.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(1.0, x).ok);  // t_out == t: the state itself
  EXPECT_EQ(x[0], 1.0);
  // One ulp ahead: below CVODE's resolution (CV_TOO_CLOSE internally).
  const double t1 = std::nextafter(1.0, 2.0);
  IntegratorStatus st = integ.IntegrateTo(t1, x);
  ASSERT_TRUE(st.ok) << st.message;
  EXPECT_EQ(integ.time(), t1);
  EXPECT_NEAR(x[0], 1.0, 1e-15);
  ASSERT_TRUE(integ.IntegrateTo(2.0, x).ok);
  EXPECT_NEAR(x[0], std::exp(-1.0), 1e-6);
  ASSERT_TRUE(integ.IntegrateTo(2.0, x).ok);
}

TEST(CvodeIntegrator, InvalidStateScaleThrows) {
  struct BadScale : Decay {
    BadScale() : Decay(1.0) {}
    void StateScale(VecRef s) const override { s << 0.0; }
  } sys;
  CvodeIntegrator integ;
  Eigen::VectorXd x0(1);
  x0 << 1.0;
  EXPECT_THROW(integ.Reset(sys, 0.0, x0), std::invalid_argument);
}

TEST(CvodeIntegrator, ResetReusesMemoryAndReproducesResults) {
  Oscillator osc(3.0);
  Decay decay(2.0);
  Eigen::VectorXd x0(2), x1(1), a(2), b(2), c(1);
  x0 << 1.0, 0.5;
  x1 << 2.0;
  CvodeIntegrator integ;
  integ.Reset(osc, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(4.0, a).ok);
  const IntegratorStats first = integ.stats();
  integ.Reset(osc, 0.0, x0);  // same size: CVodeReInit path
  EXPECT_EQ(integ.stats().steps, 0);
  ASSERT_TRUE(integ.IntegrateTo(4.0, b).ok);
  EXPECT_EQ(a, b);  // deterministic: bit-identical
  EXPECT_EQ(integ.stats().steps, first.steps);
  integ.Reset(decay, 0.0, x1);  // different size: rebuilt
  ASSERT_TRUE(integ.IntegrateTo(1.0, c).ok);
  EXPECT_NEAR(c[0], 2.0 * std::exp(-2.0), 1e-6);
  integ.Reset(osc, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(4.0, b).ok);
  EXPECT_EQ(a, b);
  // A system with roots, then one without, on the same memory.
  Kink kink;
  Eigen::VectorXd k0(1);
  k0 << 0.0;
  integ.Reset(kink, 0.0, k0);
  ASSERT_TRUE(integ.IntegrateTo(2.0, c).ok);
  EXPECT_EQ(integ.stats().root_returns, 1);
  integ.Reset(decay, 0.0, x1);
  ASSERT_TRUE(integ.IntegrateTo(2.0, c).ok);
  EXPECT_EQ(integ.stats().root_returns, 0);
}

TEST(CvodeIntegrator, MoveKeepsIntegrating) {
  Decay sys(1.0);
  CvodeIntegrator a;
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  a.Reset(sys, 0.0, x0);
  ASSERT_TRUE(a.IntegrateTo(1.0, x).ok);
  CvodeIntegrator b(std::move(a));
  ASSERT_TRUE(b.IntegrateTo(2.0, x).ok);
  EXPECT_NEAR(x[0], std::exp(-2.0), 1e-7);
  EXPECT_THROW((void)a.time(), std::logic_error);  // NOLINT(bugprone-use-after-move)
  CvodeIntegrator c;
  c = std::move(b);
  ASSERT_TRUE(c.IntegrateTo(3.0, x).ok);
  EXPECT_NEAR(x[0], std::exp(-3.0), 1e-7);
}

TEST(CvodeIntegrator, NameAndStatsReport) {
  EXPECT_EQ(CvodeIntegrator().name(), "cvode-bdf");
  CvodeOptions o;
  o.method = Method::kAdams;
  CvodeIntegrator integ(o);
  EXPECT_EQ(integ.name(), "cvode-adams");
  Decay sys(1.0);
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(1.0, x).ok);
  const std::string report = integ.StatsReport();
  EXPECT_TRUE(Contains(report, "steps=" + std::to_string(integ.stats().steps)));
  EXPECT_TRUE(Contains(report, "rhs="));
  EXPECT_EQ(report.find('\n'), std::string::npos);
  EXPECT_TRUE(integ.last_solver_message().empty());
}

// ---------------------------------------------------------------------------
// IntegrateOutputs.

TEST(CvodeIntegrator, IntegrateOutputsFillsRows) {
  Oscillator sys(1.0);
  CvodeIntegrator integ(MakeOptions(Method::kBdf, 1e-9, 1e-12));
  Eigen::VectorXd x0(2);
  x0 << 1.0, 0.0;
  Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(21, 0.0, 2.0);
  Eigen::MatrixXd X;
  IntegratorStatus st = IntegrateOutputs(integ, sys, 0.0, x0, t, &X);
  ASSERT_TRUE(st.ok) << st.message;
  ASSERT_EQ(X.rows(), 21);
  ASSERT_EQ(X.cols(), 2);
  for (int i = 0; i < 21; ++i) {
    EXPECT_NEAR(X(i, 0), std::cos(t[i]), 1e-7);
    EXPECT_NEAR(X(i, 1), -std::sin(t[i]), 1e-7);
  }
  Eigen::VectorXd unsorted(3);
  unsorted << 0.0, 1.0, 0.5;
  EXPECT_THROW(IntegrateOutputs(integ, sys, 0.0, x0, unsorted, &X), std::invalid_argument);
  EXPECT_THROW(IntegrateOutputs(integ, sys, 0.0, x0, t, nullptr), std::invalid_argument);
}

TEST(CvodeIntegrator, IntegrateOutputsReportsTheFailedOutput) {
  NonFiniteAfter sys(0.5, kNaN);
  CvodeIntegrator integ;
  Eigen::VectorXd x0(2);
  x0 << 1.0, 1.0;
  Eigen::VectorXd t = Eigen::VectorXd::LinSpaced(11, 0.0, 1.0);
  Eigen::MatrixXd X;
  IntegratorStatus st = IntegrateOutputs(integ, sys, 0.0, x0, t, &X);
  ASSERT_FALSE(st.ok);
  // Outputs at 0, 0.1, ..., 0.4 succeed; the RHS is NaN from t = 0.5 on.
  EXPECT_TRUE(Contains(st.message, "output 5 of 11 (t = 0.5): CVODE failed"));
  ASSERT_EQ(X.rows(), 11);
  EXPECT_NEAR(X(4, 0), std::exp(-0.4), 1e-6);
  EXPECT_TRUE(std::isnan(X(5, 0)));
  EXPECT_TRUE(std::isnan(X(10, 1)));
}

// ---------------------------------------------------------------------------
// Options.

TEST(CvodeOptions, IsValidNamesTheViolatedConstraint) {
  std::string error;
  EXPECT_TRUE(CvodeOptions().IsValid(&error));
  EXPECT_TRUE(CvodeOptions().IsValid(nullptr));

  auto check = [](CvodeOptions o, const std::string& expected) {
    std::string err;
    EXPECT_FALSE(o.IsValid(&err));
    EXPECT_EQ(err, expected);
    EXPECT_FALSE(o.IsValid(nullptr));
    try {
      CvodeIntegrator integ(o);
      ADD_FAILURE() << "constructor accepted: " << expected;
    } catch (const std::invalid_argument& e) {
      EXPECT_TRUE(Contains(e.what(), expected));
    }
  };
  CvodeOptions o;
  o.rtol = -1;
  check(o, "rtol = -1. Violated constraint: rtol > 0");
  o = {};
  o.rtol = kNaN;
  check(o, "rtol = nan. Violated constraint: rtol > 0");
  o = {};
  o.rtol = 1.0;
  check(o, "rtol = 1. Violated constraint: rtol < 1");
  o = {};
  o.atol = -1e-3;
  check(o, "atol = -0.001. Violated constraint: atol >= 0");
  o = {};
  o.max_step = -0.5;
  check(o, "max_step = -0.5. Violated constraint: max_step >= 0");
  o = {};
  o.initial_step = -2;
  check(o, "initial_step = -2. Violated constraint: initial_step >= 0");
  o = {};
  o.max_num_steps = 0;
  check(o, "max_num_steps = 0. Violated constraint: max_num_steps > 0");
  o = {};
  o.max_order = 6;
  check(o, "max_order = 6. Violated constraint: max_order <= 5 for method bdf");
  o = {};
  o.method = Method::kAdams;
  o.max_order = 12;
  EXPECT_TRUE(o.IsValid(nullptr));
  o.max_order = 13;
  check(o, "max_order = 13. Violated constraint: max_order <= 12 for method adams");
  o = {};
  o.max_order = -1;
  check(o, "max_order = -1. Violated constraint: max_order >= 0");
  o = {};
  o.max_root_restarts = -1;
  check(o, "max_root_restarts = -1. Violated constraint: max_root_restarts >= 0");

  // Valid non-defaults are honoured.
  o = {};
  o.max_order = 2;
  o.max_step = 0.01;
  o.initial_step = 1e-4;
  CvodeIntegrator integ(o);
  Decay sys(1.0);
  Eigen::VectorXd x0(1), x(1);
  x0 << 1.0;
  integ.Reset(sys, 0.0, x0);
  ASSERT_TRUE(integ.IntegrateTo(1.0, x).ok);
  EXPECT_GE(integ.stats().steps, 100);  // max_step = 0.01 on [0, 1]
  EXPECT_LE(integ.stats().last_step, 0.01 + 1e-15);
}

TEST(CvodeOptions, MethodStringRoundTrip) {
  for (Method m : {Method::kBdf, Method::kAdams}) {
    Method parsed = m == Method::kBdf ? Method::kAdams : Method::kBdf;
    EXPECT_TRUE(CvodeOptions::FromString(CvodeOptions::ToString(m), &parsed));
    EXPECT_EQ(parsed, m);
  }
  EXPECT_EQ(CvodeOptions::ToString(Method::kBdf), "bdf");
  EXPECT_EQ(CvodeOptions::ToString(Method::kAdams), "adams");
  Method m = Method::kBdf;
  EXPECT_TRUE(CvodeOptions::FromString("ADAMS", &m));
  EXPECT_EQ(m, Method::kAdams);
  EXPECT_FALSE(CvodeOptions::FromString("rk4", &m));
  EXPECT_EQ(m, Method::kAdams);  // unchanged
}

}  // namespace
}  // namespace revdmp
