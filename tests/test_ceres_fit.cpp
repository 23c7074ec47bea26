// Ceres fitting (solvers/revdmp/solvers/ceres_fit.hpp): derivatives of both residual
// types against finite differences, the trajectory fit never worse than the
// least squares it starts from (real LASA and robot3d data, evaluated with
// CVODE), several demonstrations, non-finite values, options and the CLI.
#include <ceres/dynamic_autodiff_cost_function.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/solvers/ceres_fit.hpp"
#include "revdmp/solvers/ceres_fit_costs.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/error.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/rdmp_kernel.hpp"
#include "test_util.hpp"

namespace revdmp {
namespace {

// A one-DOF minimum-jerk-like movement with a bump: smooth, not in the span
// of a few Gaussians, so the fits have something to do.
Demonstration OneDofDemo(int K = 150, double T = 1.5) {
  Demonstration d;
  d.dof_names = {"q"};
  d.source = "synthetic one-DOF";
  d.t.resize(K);
  d.y.resize(K, 1);
  for (int k = 0; k < K; ++k) {
    const double t = T * k / (K - 1), u = t / T;
    d.t(k) = t;
    d.y(k, 0) = 0.3 + 0.8 * u * u * u * (10 - 15 * u + 6 * u * u) + 0.15 * std::sin(2 * M_PI * u) * u * (1 - u);
  }
  return d;
}

// The residual blocks of FitRdmp for a one-DOF model (the sub-model is the
// model itself), as ceres_fit.cpp builds them.
ceres_fit::RdmpDofProblem OneDofProblem(const RdmpModel& m, const Demonstration& d) {
  ceres_fit::RdmpDofProblem pb;
  pb.sub = std::make_shared<RdmpModel>(m);
  pb.basis = ceres_fit::RdmpBasisParametrisation(m);
  pb.dof_name = m.dof_names[0];
  pb.total_dofs = 1;
  pb.log = std::make_shared<ceres_fit::NonFiniteLog>();
  ceres_fit::DofSeries s;
  s.source = d.source;
  std::vector<std::string> notes;
  const Eigen::MatrixXd yd = LearningVelocities(d, m.options.velocities, &notes, m.options.smoothing);
  for (int k = 0; k < d.samples(); ++k) {
    s.t.push_back(d.t(k) - d.t(0));
    s.y.push_back(d.y(k, 0));
    s.yd.push_back(yd(k, 0));
  }
  s.map = MakeDofMap(m.amplitude[0], d.y(0, 0), d.y(d.samples() - 1, 0), m.options.amplitude.min_scale);
  s.lambda = 1.0;
  s.range = d.y.col(0).maxCoeff() - d.y.col(0).minCoeff();
  pb.series.push_back(s);
  return pb;
}

struct Params {
  std::vector<double> wf, wr, u, ell;
};

// The least-squares start, moved off it (a gradient check at an optimum only
// checks derivatives near zero) and with the basis perturbed.
Params StartParams(const RdmpModel& m, const ceres_fit::BasisParametrisation& bp) {
  Params p;
  const int N = m.basis.size();
  for (int i = 0; i < N; ++i) {
    p.wf.push_back(m.w_fwd(0, i) + 0.05 * std::sin(1.0 + i));
    p.wr.push_back(m.w_rev(0, i) - 0.04 * std::cos(2.0 + i));
  }
  ceres_fit::BasisParametrisation b = bp;
  b.FromBasis(m.basis, &p.u, &p.ell);
  for (int i = 0; i < N; ++i) {
    p.u[static_cast<size_t>(i)] += 0.1 * std::sin(3.0 * i);
    p.ell[static_cast<size_t>(i)] += 0.1 * std::cos(5.0 * i);
  }
  return p;
}

// Ceres' GradientChecker: its central differences (Ridders' extrapolation)
// against the cost's Jacobian. Its own verdict compares every entry
// relatively, which fails on entries of 1e-16 (the influence of a weight on
// samples long before its basis function is active), where the difference
// quotient is rounding noise; so each entry is compared with the largest of
// its block instead. Tolerance: a central difference of a smooth function
// computed in double through ~150 RK4 steps is good to ~1e-8 of the scale.
constexpr double kGradientTolerance = 1e-6;

void CheckGradient(const ceres::CostFunction& cost, const std::vector<double*>& blocks, const char* what) {
  ceres::NumericDiffOptions nd;
  nd.ridders_relative_initial_step_size = 1e-3;
  const std::vector<const ceres::Manifold*>* no_manifolds = nullptr;
  ceres::GradientChecker checker(&cost, no_manifolds, nd);
  ceres::GradientChecker::ProbeResults results;
  checker.Probe(blocks.data(), kGradientTolerance, &results);
  ASSERT_TRUE(results.return_value) << what;
  ASSERT_EQ(results.jacobians.size(), blocks.size());
  for (size_t b = 0; b < results.jacobians.size(); ++b) {
    const Eigen::MatrixXd& ad = results.jacobians[b];
    const Eigen::MatrixXd& fd = results.numeric_jacobians[b];
    const double scale = fd.cwiseAbs().maxCoeff();
    // Not a vacuous check: the Jacobian is non-zero in every block.
    ASSERT_GT(scale, 0.0) << what << " block " << b;
    Eigen::Index r, c;
    const double worst = (ad - fd).cwiseAbs().maxCoeff(&r, &c);
    EXPECT_LE(worst, kGradientTolerance * scale)
        << what << " block " << b << ": entry (" << r << ", " << c << ") automatic " << ad(r, c) << ", numeric "
        << fd(r, c) << ", block scale " << scale;
  }
}

class GradientCheck : public ::testing::Test {
 protected:
  void SetUp() override {
    demo_ = OneDofDemo();
    RdmpOptions o;
    o.basis_count = 8;
    model_ = LearnRdmp(demo_, o);
    pb_ = OneDofProblem(model_, demo_);
    p_ = StartParams(model_, pb_.basis);
  }
  Demonstration demo_;
  RdmpModel model_;
  ceres_fit::RdmpDofProblem pb_;
  Params p_;
};

TEST_F(GradientCheck, TargetResidualForwardAndReverse) {
  for (bool reverse : {false, true}) {
    const ceres_fit::RdmpDofCost cost(ceres_fit::RdmpDofCost::Kind::kTarget, pb_, false, 0.0, reverse);
    CheckGradient(cost, {reverse ? p_.wr.data() : p_.wf.data(), p_.u.data(), p_.ell.data()},
                  reverse ? "reverse target (22)" : "forward target (22)");
  }
}

TEST_F(GradientCheck, TrajectoryResidualForward) {
  const ceres_fit::RdmpDofCost cost(ceres_fit::RdmpDofCost::Kind::kTrajectory, pb_, false, 0.0);
  CheckGradient(cost, {p_.wf.data(), p_.u.data(), p_.ell.data()}, "forward rollout");
}

TEST_F(GradientCheck, TrajectoryResidualForwardAndBackwardWithSubsteps) {
  const ceres_fit::RdmpDofCost cost(ceres_fit::RdmpDofCost::Kind::kTrajectory, pb_, true, 0.004);
  ASSERT_TRUE(cost.layout().has_rev);
  CheckGradient(cost, {p_.wf.data(), p_.wr.data(), p_.u.data(), p_.ell.data()}, "forward and backward rollout");
}

// Jacobian of `cost` at `blocks` (one row-major R x N matrix per block) and
// its residuals.
struct Evaluated {
  std::vector<double> r;
  std::vector<std::vector<double>> J;
};
Evaluated EvaluateCost(const ceres::CostFunction& cost, const std::vector<double*>& blocks, int R, int N) {
  Evaluated e;
  e.r.resize(static_cast<size_t>(R));
  e.J.assign(blocks.size(), std::vector<double>(static_cast<size_t>(R * N)));
  std::vector<double*> jp;
  for (auto& j : e.J) jp.push_back(j.data());
  EXPECT_TRUE(cost.Evaluate(blocks.data(), e.r.data(), jp.data()));
  return e;
}

// RdmpDofCost's trajectory values come from its own rollout on the tabulated
// phase part of the kernel (StagePhase), with and without Jacobians; they
// must be the reference functor's double rollout to the bit, so that every
// Ceres evaluation sees one objective: forward, forward and backward, with
// sub-steps (3 per sample at 0.004, one stage on the phase centre).
TEST_F(GradientCheck, TrajectoryValuesEqualTheReferenceRolloutToTheBit) {
  const int N = model_.basis.size();
  for (const auto& [backward, max_step] : {std::pair{false, 0.0}, std::pair{true, 0.002}, std::pair{true, 0.004}}) {
    const ceres_fit::RdmpDofCost cost(ceres_fit::RdmpDofCost::Kind::kTrajectory, pb_, backward, max_step);
    const ceres_fit::RdmpTrajectoryFunctor functor(pb_, backward, max_step);
    const int R = functor.num_residuals();
    ASSERT_EQ(cost.num_residuals(), R);
    std::vector<double*> blocks = {p_.wf.data()};
    if (backward) blocks.push_back(p_.wr.data());
    blocks.push_back(p_.u.data());
    blocks.push_back(p_.ell.data());
    std::vector<double> ref(static_cast<size_t>(R)), values(ref.size());
    ASSERT_TRUE(functor(blocks.data(), ref.data()));
    ASSERT_TRUE(cost.Evaluate(blocks.data(), values.data(), nullptr));
    const Evaluated with_jacobian = EvaluateCost(cost, blocks, R, N);
    for (int k = 0; k < R; ++k) {
      EXPECT_EQ(values[static_cast<size_t>(k)], ref[static_cast<size_t>(k)]) << "max_step " << max_step << " residual " << k;
      EXPECT_EQ(with_jacobian.r[static_cast<size_t>(k)], ref[static_cast<size_t>(k)]) << "max_step " << max_step << " residual " << k;
    }
  }
}

// The forward-sensitivity Jacobian of RdmpDofCost (the default) equals the
// plain automatic derivative of the reference functor (every parameter a Jet
// direction) and the windowed Jets of each RK4 step (the earlier path), for
// the forward rollout and for forward and backward with sub-steps.
// Residuals: the same formula, in double (production) and in the value part
// of Jets (reference), whose functions (pow of two Jets) round differently:
// a few ulps of the largest residual after ~150-600 steps. Jacobians: the
// window leaves out terms below 1e-17 relative (kWindowExponent), and the
// summation order differs: round-off of the chain over the steps. With 3
// sub-steps per sample (max_step 0.004) an RK4 stage lands on the phase
// centre s = 0 (t = T/2); there the Jet paths evaluate every derivative part
// of that stage at s = +-kPhaseGuard (KernelDerivatives' guard), while the
// sensitivities take the phase part in double at s itself (the table): one
// stage differs by O(kPhaseGuard) relative, 1.2e-10 of the largest entry
// here, hence the looser tolerance.
TEST_F(GradientCheck, SensitivityJacobianEqualsPlainAutodiffAndJets) {
  constexpr double kResidualTolerance = 1e-13;
  constexpr double kJacobianTolerance = 1e-10;
  constexpr double kGuardStageTolerance = 1e-9;
  const int N = model_.basis.size();
  struct Case {
    bool backward;
    double max_step, tolerance;
  };
  for (const Case& cs : {Case{false, 0.0, kJacobianTolerance}, Case{true, 0.002, kJacobianTolerance},
                         Case{true, 0.004, kGuardStageTolerance}}) {
    const bool backward = cs.backward;
    const double max_step = cs.max_step;
    const double kJacobianTol = cs.tolerance;
    const ceres_fit::RdmpDofCost cost(ceres_fit::RdmpDofCost::Kind::kTrajectory, pb_, backward, max_step);
    ceres_fit::RdmpDofCost jets(ceres_fit::RdmpDofCost::Kind::kTrajectory, pb_, backward, max_step);
    jets.UseJetSensitivities(true);
    auto* functor = new ceres_fit::RdmpTrajectoryFunctor(pb_, backward, max_step);
    ceres::DynamicAutoDiffCostFunction<ceres_fit::RdmpTrajectoryFunctor, 8> reference(functor);
    const int nb = cost.layout().num_blocks();
    ASSERT_EQ(nb, backward ? 4 : 3);
    for (int b = 0; b < nb; ++b) reference.AddParameterBlock(N);
    reference.SetNumResiduals(functor->num_residuals());
    const int R = functor->num_residuals();
    ASSERT_EQ(cost.num_residuals(), R);
    std::vector<double*> blocks = {p_.wf.data()};
    if (backward) blocks.push_back(p_.wr.data());
    blocks.push_back(p_.u.data());
    blocks.push_back(p_.ell.data());
    const Evaluated a = EvaluateCost(cost, blocks, R, N), j = EvaluateCost(jets, blocks, R, N),
                    ref = EvaluateCost(reference, blocks, R, N);
    const double rmax = Eigen::Map<const Eigen::VectorXd>(ref.r.data(), R).cwiseAbs().maxCoeff();
    ASSERT_GT(rmax, 0.0);
    for (int k = 0; k < R; ++k) {
      EXPECT_NEAR(a.r[static_cast<size_t>(k)], ref.r[static_cast<size_t>(k)], kResidualTolerance * rmax) << k;
      EXPECT_EQ(a.r[static_cast<size_t>(k)], j.r[static_cast<size_t>(k)]) << k;  // the same double rollout
    }
    for (int b = 0; b < nb; ++b) {
      const Eigen::Map<const Eigen::VectorXd> va(a.J[static_cast<size_t>(b)].data(), R * N),
          vj(j.J[static_cast<size_t>(b)].data(), R * N), vr(ref.J[static_cast<size_t>(b)].data(), R * N);
      const double scale = vr.cwiseAbs().maxCoeff();
      ASSERT_GT(scale, 0.0) << "block " << b;
      EXPECT_LE((va - vr).cwiseAbs().maxCoeff(), kJacobianTol * scale) << "max_step " << max_step << " block " << b;
      EXPECT_LE((va - vj).cwiseAbs().maxCoeff(), kJacobianTol * scale) << "max_step " << max_step << " block " << b;
    }
  }
}

// CompressedCost hands Ceres R and Q^T r instead of J and r. What
// Levenberg-Marquardt uses must be the same: the cost, the gradient J^T r and
// the Gauss-Newton matrix J^T J, for every subset of free blocks Ceres may ask
// for (all; the weights only, as in the separable stage; the basis only), and
// the cost at a point evaluated without Jacobians. Householder QR is backward
// stable: R is the exact factor of J + dJ with |dJ| <= c P eps |J| (P <= 32
// columns here), so J^T J and J^T r agree to ~1e-14 of their largest entry;
// kCompressionTolerance leaves two orders of margin.
TEST_F(GradientCheck, CompressedCostKeepsCostGradientAndGaussNewtonMatrix) {
  constexpr double kCompressionTolerance = 1e-12;
  const int N = model_.basis.size();
  auto* inner = new ceres_fit::RdmpDofCost(ceres_fit::RdmpDofCost::Kind::kTrajectory, pb_, true, 0.004);
  const ceres_fit::RdmpDofCost& plain = *inner;
  ASSERT_TRUE(ceres_fit::CompressedCost::Worthwhile(inner->num_residuals(), inner->parameter_block_sizes()));
  const ceres_fit::CompressedCost compressed(inner);
  const int K = plain.num_residuals(), nb = 4, P = nb * N;
  ASSERT_EQ(compressed.num_residuals(), P + 1);
  ASSERT_LT(compressed.num_residuals(), K);
  std::vector<double*> blocks = {p_.wf.data(), p_.wr.data(), p_.u.data(), p_.ell.data()};
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  // Free blocks: all, the weights only, the basis only.
  for (const std::vector<bool>& free : {std::vector<bool>{true, true, true, true}, std::vector<bool>{true, true, false, false},
                                         std::vector<bool>{false, false, true, true}}) {
    auto evaluate = [&](const ceres::CostFunction& c, int rows, Eigen::VectorXd* r, Eigen::MatrixXd* J) {
      r->resize(rows);
      std::vector<RowMat> jb(nb, RowMat::Zero(rows, N));
      std::vector<double*> jp(nb, nullptr);
      for (int b = 0; b < nb; ++b)
        if (free[static_cast<size_t>(b)]) jp[static_cast<size_t>(b)] = jb[static_cast<size_t>(b)].data();
      ASSERT_TRUE(c.Evaluate(blocks.data(), r->data(), jp.data()));
      J->resize(rows, 0);
      for (int b = 0; b < nb; ++b) {
        if (!free[static_cast<size_t>(b)]) continue;
        J->conservativeResize(rows, J->cols() + N);
        J->rightCols(N) = jb[static_cast<size_t>(b)];
      }
    };
    Eigen::VectorXd r, rc;
    Eigen::MatrixXd J, Jc;
    evaluate(plain, K, &r, &J);
    evaluate(compressed, P + 1, &rc, &Jc);
    EXPECT_NEAR(rc.squaredNorm(), r.squaredNorm(), kCompressionTolerance * r.squaredNorm());
    const Eigen::VectorXd g = J.transpose() * r, gc = Jc.transpose() * rc;
    const Eigen::MatrixXd H = J.transpose() * J, Hc = Jc.transpose() * Jc;
    ASSERT_GT(g.cwiseAbs().maxCoeff(), 0.0);
    EXPECT_LE((g - gc).cwiseAbs().maxCoeff(), kCompressionTolerance * g.cwiseAbs().maxCoeff());
    EXPECT_LE((H - Hc).cwiseAbs().maxCoeff(), kCompressionTolerance * H.cwiseAbs().maxCoeff());
    // Without Jacobians: the same cost.
    Eigen::VectorXd r0(P + 1);
    ASSERT_TRUE(compressed.Evaluate(blocks.data(), r0.data(), nullptr));
    EXPECT_NEAR(r0.squaredNorm(), r.squaredNorm(), kCompressionTolerance * r.squaredNorm());
  }
}

// The same three quantities where J^T J is singular: a zero column (a
// direction no residual sees) and a column proportional to another up to a
// relative 1e-9 perturbation (two nearly merged centres), at random scales.
// The normal equations' pivoted LDL^T then meets pivots at round-off level:
// kept where they stay consistent, otherwise the block falls back to the QR
// (qr_fallbacks). With this seed both paths occur; either must hold the cost,
// gradient and Gauss-Newton matrix to round-off of their largest entries.
TEST(CompressedCost, SingularGaussNewtonMatrixKeepsCostGradientAndMatrix) {
  constexpr double kCompressionTolerance = 1e-12;
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  // r = J x + b with a fixed J (blocks of 3 and 4 columns).
  class Linear final : public ceres::CostFunction {
   public:
    Linear(Eigen::MatrixXd J, Eigen::VectorXd b) : J_(std::move(J)), b_(std::move(b)) {
      set_num_residuals(static_cast<int>(J_.rows()));
      mutable_parameter_block_sizes()->push_back(3);
      mutable_parameter_block_sizes()->push_back(4);
    }
    bool Evaluate(double const* const* x, double* r, double** jac) const override {
      Eigen::VectorXd xv(7);
      xv << x[0][0], x[0][1], x[0][2], x[1][0], x[1][1], x[1][2], x[1][3];
      Eigen::Map<Eigen::VectorXd>(r, J_.rows()) = J_ * xv + b_;
      if (jac && jac[0]) Eigen::Map<RowMat>(jac[0], J_.rows(), 3) = J_.leftCols(3);
      if (jac && jac[1]) Eigen::Map<RowMat>(jac[1], J_.rows(), 4) = J_.rightCols(4);
      return true;
    }
   private:
    Eigen::MatrixXd J_;
    Eigen::VectorXd b_;
  };
  std::srand(7);
  long fallbacks = 0;
  const int kTrials = 40, K = 30;
  for (int trial = 0; trial < kTrials; ++trial) {
    Eigen::MatrixXd J = Eigen::MatrixXd::Random(K, 7);
    J.col(2).setZero();
    J.col(5) = (1.0 + 1e-9 * Eigen::VectorXd::Random(K).array()).matrix().cwiseProduct(J.col(1)) *
               std::pow(10.0, 4.0 * (std::rand() / double(RAND_MAX)) - 2.0);
    const Eigen::VectorXd b = Eigen::VectorXd::Random(K);
    const ceres_fit::CompressedCost compressed(new Linear(J, b));
    double x0[3] = {0.1, -0.2, 0.3}, x1[4] = {0.5, 0.0, -0.4, 0.2};
    const double* x[2] = {x0, x1};
    Eigen::VectorXd rc(8);
    RowMat j0(8, 3), j1(8, 4);
    double* jp[2] = {j0.data(), j1.data()};
    ASSERT_TRUE(compressed.Evaluate(x, rc.data(), jp));
    Eigen::VectorXd xv(7);
    xv << x0[0], x0[1], x0[2], x1[0], x1[1], x1[2], x1[3];
    const Eigen::VectorXd r = J * xv + b;
    Eigen::MatrixXd Jc(8, 7);
    Jc << j0, j1;
    const Eigen::VectorXd g = J.transpose() * r, gc = Jc.transpose() * rc;
    const Eigen::MatrixXd H = J.transpose() * J, Hc = Jc.transpose() * Jc;
    EXPECT_NEAR(rc.squaredNorm(), r.squaredNorm(), kCompressionTolerance * r.squaredNorm()) << trial;
    EXPECT_LE((g - gc).cwiseAbs().maxCoeff(), kCompressionTolerance * g.cwiseAbs().maxCoeff()) << trial;
    EXPECT_LE((H - Hc).cwiseAbs().maxCoeff(), kCompressionTolerance * H.cwiseAbs().maxCoeff()) << trial;
    fallbacks += compressed.qr_fallbacks();
  }
  EXPECT_GT(fallbacks, 0);
  EXPECT_LT(fallbacks, kTrials);
}

// At the phase centre s = 0 the gating's 1 - z^2 rounds to 1 and the Jet
// derivative of log1p(-1) is 0 * inf = NaN although the phase carries no
// derivative; KernelDerivatives must detect it (in the derivative parts:
// ceres::isfinite of a Jet looks at the value only) and re-evaluate. The
// phases are those an RK4 stage reaches there (found on 3D_Cshape_bottom#0,
// where T/2 is a sample time).
TEST_F(GradientCheck, DerivativesFiniteAtThePhaseCentre) {
  using J = ceres::Jet<double, 3>;
  const int N = model_.basis.size();
  std::vector<J> c(static_cast<size_t>(N)), h(c.size()), w(c.size()), phi(c.size());
  for (int i = 0; i < N; ++i) {
    c[static_cast<size_t>(i)] = J(model_.basis.centres()(i));
    h[static_cast<size_t>(i)] = J(model_.basis.widths()(i));
    w[static_cast<size_t>(i)] = J(model_.w_fwd(0, i), 1);  // a weight direction
  }
  c[2].v[2] = 1.0;  // a centre direction
  const rdmp_kernel::Params<J> P = ceres_fit::detail::MakeParams(model_, c.data(), h.data(), w.data(), w.data());
  const DofMap map = pb_.series[0].map;
  for (double s : {0.0, 1e-16, -6.49e-15, 6.26e-15, 5e-9, -5e-8}) {
    J x[2] = {J(s), J(0.7, 0)}, xd[2];
    ceres_fit::KernelDerivatives(model_, &map, 1.0, P, x, xd, phi.data());
    EXPECT_TRUE(ceres_fit::IsFiniteScalar(xd[1])) << "s = " << s << ": " << xd[1];
    // Continuity: the derivatives equal those just off the centre.
    J xo[2] = {J(2e-7), J(0.7, 0)}, xdo[2];
    ceres_fit::KernelDerivatives(model_, &map, 1.0, P, xo, xdo, phi.data());
    for (int d = 0; d < 3; ++d) EXPECT_NEAR(xd[1].v[d], xdo[1].v[d], 1e-5 * (1.0 + std::abs(xdo[1].v[d]))) << s << " " << d;
  }
  // A Jet with a NaN derivative is not finite.
  J bad(1.0, 0);
  bad.v[1] = NAN;
  EXPECT_FALSE(ceres_fit::IsFiniteScalar(bad));
}

// ---------------------------------------------------------------------------
// Options, enums
// ---------------------------------------------------------------------------

TEST(CeresFitOptions, IsValidNamesTheConstraintAndValue) {
  CeresFitOptions o;
  std::string err;
  EXPECT_TRUE(o.IsValid(&err)) << err;
  o.num_threads = 0;
  EXPECT_FALSE(o.IsValid(&err));
  EXPECT_EQ(err, "num_threads = 0. Violated constraint: num_threads > 0");
  o = CeresFitOptions{};
  o.regularisation = -1.0;
  EXPECT_FALSE(o.IsValid(&err));
  EXPECT_NE(err.find("regularisation = -1"), std::string::npos) << err;
  o = CeresFitOptions{};
  o.free = FreeParameters{false, false, false};
  EXPECT_FALSE(o.IsValid(&err));
  EXPECT_NE(err.find("free = none"), std::string::npos) << err;
}

TEST(CeresFitOptions, EnumsRoundTrip) {
  for (FitMethod m : {FitMethod::kLwr, FitMethod::kLeastSquares, FitMethod::kCeresTarget, FitMethod::kCeresTrajectory}) {
    FitMethod back;
    ASSERT_TRUE(FromString(ToString(m), &back));
    EXPECT_EQ(back, m);
  }
  FitMethod m;
  EXPECT_FALSE(FromString("ceres", &m));
  FreeParameters f;
  ASSERT_TRUE(FromString("weights,widths", &f));
  EXPECT_TRUE(f.weights && !f.centres && f.widths);
  EXPECT_EQ(ToString(f), "weights,widths");
  EXPECT_FALSE(FromString("weights,heights", &f));
  EXPECT_FALSE(FromString("", &f));
}

// ---------------------------------------------------------------------------
// Fits on synthetic data
// ---------------------------------------------------------------------------

RdmpOptions WithBasis(int N) {
  RdmpOptions o;
  o.basis_count = N;
  return o;
}

CeresFitOptions WithIterations(int iterations) {
  CeresFitOptions o;
  o.max_num_iterations = iterations;
  return o;
}

double TotalRmsPct(const std::vector<DofErrors>& errs) {
  double s = 0.0;
  for (const auto& e : errs) s += e.rmse_pct() * e.rmse_pct();
  return std::sqrt(s / static_cast<double>(errs.size()));
}

// CVODE at the tolerance of the report (the RolloutOptions defaults).
std::vector<DofErrors> CvodeErrors(const RdmpModel& m, const Demonstration& d) {
  RdmpSystem sys(m);
  return ReproductionErrors(sys, d, RolloutOptions{}, DemonstrationSpeed(m, d));
}

TEST(CeresFit, SummaryIsRecordedAndCostsDecrease) {
  const Demonstration d = OneDofDemo();
  const RdmpOptions o = WithBasis(8);
  const CeresFitOptions fo = WithIterations(30);
  for (FitMethod method : {FitMethod::kCeresTarget, FitMethod::kCeresTrajectory}) {
    CeresFitSummary s;
    const RdmpModel m = FitRdmp(d, o, method, fo, &s);
    EXPECT_TRUE(s.usable) << s.FullReport();
    EXPECT_GT(s.iterations, 0);
    EXPECT_LE(s.final_cost, s.initial_cost) << s.FullReport();
    EXPECT_GT(s.initial_cost, 0.0);
    EXPECT_FALSE(s.stages.empty());
    const FitInfo& fi = m.info.fit;
    EXPECT_EQ(fi.method, ToString(method));
    EXPECT_EQ(fi.objective, method == FitMethod::kCeresTarget ? "target" : "trajectory");
    EXPECT_EQ(fi.start, "ls");
    EXPECT_EQ(fi.iterations, s.iterations);
    EXPECT_EQ(fi.converged, s.converged);
    EXPECT_GT(fi.time_seconds, 0.0);
    EXPECT_EQ(fi.stages.size(), s.stages.size());
  }
}

// The benchmark's demonstration (bench_common.hpp SineDemo: 3 DOF, sums of
// sines), smaller: K = 300, N = 15. The default fit (forward sensitivities)
// takes the iterates of the Jet path it replaced: the same iteration count
// and the same cost to the round-off of the derivatives (relative 1e-9 of
// the cost). (Like the benchmark case, the joint stage still reaches the
// 100-iteration limit, gaining ~1 % per 10 iterations: not converged.)
Demonstration SinesDemo(int K, int D) {
  Demonstration d;
  d.source = "synthetic sines";
  d.t.resize(K);
  d.y.resize(K, D);
  for (int j = 0; j < D; ++j) d.dof_names.push_back("q" + std::to_string(j));
  for (int k = 0; k < K; ++k) {
    const double u = static_cast<double>(k) / (K - 1);
    d.t(k) = 2.45 * u;
    for (int j = 0; j < D; ++j) {
      double y = (1.0 + 0.1 * j) * u;
      for (int r = 1; r <= 3; ++r) y += 0.3 / r * (std::sin(M_PI * r * u + 0.7 * r + 1.3 * j) - std::sin(0.7 * r + 1.3 * j));
      d.y(k, j) = y;
    }
  }
  return d;
}

TEST(CeresFit, SensitivityFitReachesTheJetPathsCost) {
  const Demonstration d = SinesDemo(300, 3);
  const RdmpOptions o = WithBasis(15);
  CeresFitOptions fo;
  CeresFitSummary s, sj;
  FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &s);
  fo.jet_sensitivities = true;
  FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &sj);
  EXPECT_TRUE(s.usable) << s.FullReport();
  EXPECT_EQ(s.iterations, sj.iterations) << s.FullReport() << sj.FullReport();
  EXPECT_LT(s.final_cost, 0.01 * s.initial_cost) << s.FullReport();
  EXPECT_LE(s.final_cost, sj.final_cost * (1.0 + 1e-9)) << s.FullReport() << sj.FullReport();
}

// Compressed residual blocks (the default) give the fit the iterates of the
// uncompressed ones: cost, gradient and Gauss-Newton matrix agree to
// round-off (test above), so the same iteration count and the same cost to
// the round-off that ~100 Levenberg-Marquardt iterations amplify (1e-9
// relative). The benchmark's sines again (K = 300, N = 15).
TEST(CeresFit, CompressedResidualsTakeTheSameIterates) {
  const Demonstration d = SinesDemo(300, 3);
  const RdmpOptions o = WithBasis(15);
  CeresFitOptions fo;
  CeresFitSummary s, su;
  FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &s);
  fo.compress_residuals = false;
  FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &su);
  EXPECT_TRUE(s.usable) << s.FullReport();
  EXPECT_EQ(s.iterations, su.iterations) << s.FullReport() << su.FullReport();
  EXPECT_NEAR(s.final_cost, su.final_cost, 1e-9 * su.final_cost) << s.FullReport() << su.FullReport();
  EXPECT_LT(s.final_cost, 0.01 * s.initial_cost) << s.FullReport();
}

// The stall test looks at the objective at the current point: Ceres reports
// a rejected step with the candidate's (higher) cost, which must neither stop
// a fit that still decreases nor count as progress.
TEST(CeresFit, StallTestIgnoresRejectedCandidates) {
  ceres_fit::NonFiniteLog log;
  ceres_fit::FitCallback cb(&log, 1e-3, 3);
  auto step = [&](double cost, bool ok) {
    ceres::IterationSummary it;
    it.cost = cost;
    it.step_is_successful = ok;
    return cb(it);
  };
  EXPECT_EQ(step(10.0, true), ceres::SOLVER_CONTINUE);
  EXPECT_EQ(step(9.0, true), ceres::SOLVER_CONTINUE);
  EXPECT_EQ(step(8.0, true), ceres::SOLVER_CONTINUE);
  // Rejected, candidate above the cost 3 iterations earlier: the point is at 8, 20 % below 10.
  EXPECT_EQ(step(50.0, false), ceres::SOLVER_CONTINUE);
  EXPECT_EQ(step(7.0, true), ceres::SOLVER_CONTINUE);
  EXPECT_FALSE(cb.stalled());
  // Rejected steps only: the point stays at 7, no progress over 3 iterations -> stalled.
  EXPECT_EQ(step(60.0, false), ceres::SOLVER_CONTINUE);  // 8 three iterations earlier
  EXPECT_EQ(step(60.0, false), ceres::SOLVER_CONTINUE);  // 8 three iterations earlier
  EXPECT_EQ(step(60.0, false), ceres::SOLVER_TERMINATE_SUCCESSFULLY);  // 7 three iterations earlier
  EXPECT_TRUE(cb.stalled());
}

TEST(CeresFit, IterationLimitGivesBestModelMarkedNotConverged) {
  const Demonstration d = OneDofDemo();
  const RdmpOptions o = WithBasis(8);
  CeresFitOptions fo = WithIterations(1);
  fo.stall_tolerance = 0.0;
  CeresFitSummary s;
  const RdmpModel m = FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &s);
  EXPECT_EQ(s.termination_type, ceres::NO_CONVERGENCE) << s.FullReport();
  EXPECT_FALSE(s.converged);
  EXPECT_TRUE(s.usable);
  EXPECT_FALSE(m.info.fit.converged);
  EXPECT_EQ(m.info.fit.termination, "NO_CONVERGENCE");
  bool noted = false;
  for (const auto& n : m.info.notes) noted = noted || n.find("did not converge") != std::string::npos;
  EXPECT_TRUE(noted);
  // The best model so far: no worse than the start.
  EXPECT_LE(s.final_cost, s.initial_cost);
}

TEST(CeresFit, NonFiniteRolloutStopsTheFitNamingDofAndSample) {
  const Demonstration d = OneDofDemo();
  RdmpModel m = LearnRdmp(d, WithBasis(8));
  m.w_fwd.setConstant(1e150);  // finite, but the rollout overflows
  CeresFitSummary s;
  try {
    RefineRdmp({d}, FitMethod::kCeresTrajectory, CeresFitOptions{}, &m, &s);
    FAIL() << "no error";
  } catch (const NumericalError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("non-finite"), std::string::npos) << msg;
    EXPECT_NE(msg.find("DOF 'q'"), std::string::npos) << msg;
    EXPECT_NE(msg.find("sample "), std::string::npos) << msg;
    EXPECT_NE(msg.find("synthetic one-DOF"), std::string::npos) << msg;
  }
  EXPECT_EQ(s.termination_type, ceres::FAILURE);
  EXPECT_FALSE(s.usable);
}

TEST(CeresFit, ClassicDmpTargetFitAndTrajectoryRefused) {
  const Demonstration d = OneDofDemo();
  DmpOptions o;
  o.basis_count = 8;
  CeresFitOptions fo;
  fo.max_num_iterations = 20;
  CeresFitSummary s;
  const DmpModel m = FitDmp(d, o, FitMethod::kCeresTarget, fo, &s);
  EXPECT_TRUE(s.usable);
  EXPECT_LE(s.final_cost, s.initial_cost);
  EXPECT_EQ(m.info.fit.method, "ceres-target");
  EXPECT_THROW(FitDmp(d, o, FitMethod::kCeresTrajectory, fo, &s), InputError);
}

// ---------------------------------------------------------------------------
// Real data: the trajectory fit never does worse than its least-squares start
// ---------------------------------------------------------------------------

// A few shapes and one robot file keep the suite fast; analysis/fit_report.md
// covers every LASA shape and every robot3d file (its restrictions stated there).
const char* kLasaSample[] = {"Angle", "Sshape", "Worm"};

// The fit minimises the RK4 rollout at the sample spacing; CVODE (rtol 1e-8)
// differs from it by the RK4 discretisation error, far below the fit error
// (checked here, not assumed): the trajectory fit must not be worse than ls
// by more than this fraction of the ls error.
constexpr double kDiscretisationSlack = 1e-3;

void ExpectTrajectoryNoWorse(const Demonstration& d, int N, int iterations) {
  const RdmpOptions o = WithBasis(N);
  const CeresFitOptions fo = WithIterations(iterations);
  const RdmpModel ls = FitRdmp(d, o, FitMethod::kLeastSquares, fo, nullptr);
  CeresFitSummary s;
  const RdmpModel tr = FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &s);
  ASSERT_TRUE(s.usable) << s.FullReport();
  const double e_ls = TotalRmsPct(CvodeErrors(ls, d)), e_tr = TotalRmsPct(CvodeErrors(tr, d));
  std::printf("%s N=%d: ls RMS %.4f%%, ceres-trajectory %.4f%% (%d iterations, %.2f s, %s)\n", d.source.c_str(), N, e_ls,
              e_tr, s.iterations, s.time_seconds, s.converged ? "converged" : "not converged");
  EXPECT_LE(e_tr, e_ls * (1.0 + kDiscretisationSlack)) << d.source << "\n" << s.FullReport();
  // The summary's start error is the RK4 rollout of ls: it matches CVODE's.
  EXPECT_NEAR(s.initial_error_pct, e_ls, 0.05 * e_ls + 1e-6) << d.source;
}

TEST(CeresFitRealData, LasaTrajectoryFitNeverWorseThanLs) {
  REVDMP_REQUIRE_DATA();
  for (const char* shape : kLasaSample) {
    std::vector<std::string> notes;
    const Demonstration d = PrepareDemonstration(testing::DataDir() + "/lasa/" + shape + ".mat", PrepareOptions{}, &notes);
    ExpectTrajectoryNoWorse(d, 20, 20);
  }
}

TEST(CeresFitRealData, Robot3dTrajectoryFitNeverWorseThanLs) {
  REVDMP_REQUIRE_DATA();
  PrepareOptions prep;
  prep.glitches = GlitchPolicy::kRepair;
  std::vector<std::string> notes;
  const Demonstration d = PrepareDemonstration(testing::DataDir() + "/robot3d/3D_viapoint_3.mat", prep, &notes);
  ASSERT_EQ(d.dofs(), 3);
  ExpectTrajectoryNoWorse(d, 20, 20);
}

// The demonstration whose sample at T/2 put an RK4 stage on the phase centre
// (see DerivativesFiniteAtThePhaseCentre): the fit runs.
TEST(CeresFitRealData, Robot3dPhaseCentreOnASample) {
  REVDMP_REQUIRE_DATA();
  PrepareOptions prep;
  prep.load.rate_hz = 100.0;  // the file has no dt
  prep.glitches = GlitchPolicy::kRepair;
  std::vector<std::string> notes;
  const Demonstration d = PrepareDemonstration(testing::DataDir() + "/robot3d/3D_Cshape_bottom.mat", prep, &notes);
  ASSERT_EQ(d.samples() % 2, 1);  // T/2 is a sample time
  CeresFitSummary s;
  EXPECT_NO_THROW(FitRdmp(d, WithBasis(10), FitMethod::kCeresTrajectory, WithIterations(3), &s)) << s.message;
  EXPECT_TRUE(s.usable) << s.FullReport();
}

bool HasNote(const RdmpModel& m, const std::string& text) {
  for (const auto& n : m.info.notes)
    if (n.find(text) != std::string::npos) return true;
  return false;
}

// A fit of the report (formulation.md §8.9) that reduced its RK4 rollout's
// error instead of the model's: N = 50 on 3D_viapoint_2 #5, CVODE RMSE 0.50 %
// against 0.012 % for the fit's own rollout and 0.30 % for its ls start. The
// step check flags it, is closer to the exact (CVODE) rollout than the fit's
// error, and the refit at the step it names is no worse than ls.
TEST(CeresFitRealData, StepCheckFlagsAFitThatReducedItsIntegratorsError) {
  REVDMP_REQUIRE_DATA();
  PrepareOptions prep;
  prep.glitches = GlitchPolicy::kRepair;
  prep.load.index = 5;
  std::vector<std::string> notes;
  const Demonstration d = PrepareDemonstration(testing::DataDir() + "/robot3d/3D_viapoint_2.mat", prep, &notes);
  const RdmpOptions o = WithBasis(50);
  CeresFitOptions fo;
  CeresFitSummary s_ls, s;
  const RdmpModel ls = FitRdmp(d, o, FitMethod::kLeastSquares, fo, &s_ls);
  EXPECT_LT(s_ls.step_check_error_pct, 0.0);  // not a trajectory fit
  const RdmpModel m = FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &s);
  double shortest = INFINITY;
  for (int k = 1; k < d.samples(); ++k) shortest = std::min(shortest, d.t(k) - d.t(k - 1));
  EXPECT_EQ(s.step_check_max_step, shortest / kStepCheckRefinement);
  const double e_ls = TotalRmsPct(CvodeErrors(ls, d)), e_cvode = TotalRmsPct(CvodeErrors(m, d));
  std::printf("fit %.4f%%, step check %.4f%% (steps <= %.4g s), CVODE %.4f%%, ls (CVODE) %.4f%%\n", s.final_error_pct,
              s.step_check_error_pct, s.step_check_max_step, e_cvode, e_ls);
  EXPECT_GT(s.step_check_error_pct, kStepCheckRatio * s.final_error_pct) << s.BriefReport();
  EXPECT_TRUE(HasNote(m, "reduced its integrator's error")) << s.BriefReport();
  EXPECT_LT(std::abs(std::log(s.step_check_error_pct / e_cvode)), std::abs(std::log(s.final_error_pct / e_cvode)));
  EXPECT_GT(e_cvode, e_ls);  // the case the check is for

  // What the note says: refit with the check's step until the check passes.
  // (Two steps per sample still leave this fit room to shape its RK4 error,
  // 0.084 % under CVODE; four do not: docs/formulation.md §8.9.)
  RdmpModel fine = m;
  CeresFitSummary s_fine = s;
  int refits = 0;
  while (HasNote(fine, "reduced its integrator's error") && refits < 3) {
    const double step = s_fine.step_check_max_step;
    fo.max_step = step;
    fine = FitRdmp(d, o, FitMethod::kCeresTrajectory, fo, &s_fine);
    ++refits;
    EXPECT_EQ(s_fine.step_check_max_step, step / kStepCheckRefinement);
    std::printf("refit %d at %.4g s: fit %.4f%%, step check %.4f%%, CVODE %.4f%%\n", refits, step, s_fine.final_error_pct,
                s_fine.step_check_error_pct, TotalRmsPct(CvodeErrors(fine, d)));
  }
  EXPECT_FALSE(HasNote(fine, "reduced its integrator's error")) << s_fine.BriefReport();
  EXPECT_LE(s_fine.step_check_error_pct, kStepCheckRatio * s_fine.final_error_pct) << s_fine.BriefReport();
  EXPECT_LT(TotalRmsPct(CvodeErrors(fine, d)), e_ls);
}

TEST(CeresFitRealData, MultiDemonstrationModelNoWorseThanStackedLs) {
  REVDMP_REQUIRE_DATA();
  const std::string path = testing::DataDir() + "/lasa/Angle.mat";
  std::vector<Demonstration> demos;
  for (int i = 0; i < 3; ++i) {
    PrepareOptions p;
    p.load.index = i;
    std::vector<std::string> notes;
    demos.push_back(PrepareDemonstration(path, p, &notes));
  }
  const RdmpOptions o = WithBasis(15);
  const CeresFitOptions fo = WithIterations(15);
  CeresFitSummary s_ls, s_tr;
  const RdmpModel ls = FitRdmpToDemonstrations(demos, o, FitMethod::kLeastSquares, fo, &s_ls);
  const RdmpModel tr = FitRdmpToDemonstrations(demos, o, FitMethod::kCeresTrajectory, fo, &s_tr);
  EXPECT_EQ(tr.info.fit.demonstrations, 3);
  double sum_ls = 0.0, sum_tr = 0.0;
  for (const auto& d : demos) {
    const double a = TotalRmsPct(CvodeErrors(ls, d)), b = TotalRmsPct(CvodeErrors(tr, d));
    sum_ls += a * a;
    sum_tr += b * b;
  }
  std::printf("Angle, 3 demonstrations, one model: ls RMS %.4f%%, ceres-trajectory %.4f%%\n", std::sqrt(sum_ls / 3),
              std::sqrt(sum_tr / 3));
  EXPECT_LE(sum_tr, sum_ls * (1.0 + kDiscretisationSlack));
  EXPECT_THROW(FitRdmpToDemonstrations(demos, o, FitMethod::kLwr, fo, nullptr), InputError);
}

// ---------------------------------------------------------------------------
// Command line
// ---------------------------------------------------------------------------

using testing::CliResult;
using testing::RunRevdmp;

class CeresFitCli : public ::testing::Test {
 protected:
  void SetUp() override {
    const Demonstration d = OneDofDemo(120, 1.2);
    std::ofstream out(Path("demo.csv"));
    out << "t,q\n";
    for (int k = 0; k < d.samples(); ++k) out << d.t(k) << "," << d.y(k, 0) << "\n";
  }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }
  bool Exists(const std::string& path) const {
    struct stat st {};
    return stat(path.c_str(), &st) == 0;
  }
  void ExpectRefused(const std::string& flags, const std::string& needle) { ExpectRefusedOn(Path("demo.csv"), flags, needle); }
  void ExpectRefusedOn(const std::string& demo, const std::string& flags, const std::string& needle) {
    const CliResult r = RunRevdmp("learn " + demo + " -o " + Path("bad.json") + " --basis 8 " + flags);
    EXPECT_EQ(r.code, 2) << flags << "\n" << r.out;
    EXPECT_NE(r.out.find(needle), std::string::npos) << flags << ": message lacks '" << needle << "':\n" << r.out;
    EXPECT_FALSE(Exists(Path("bad.json"))) << flags;
  }
  nlohmann::json ReadJson(const std::string& name) const {
    std::ifstream in(Path(name));
    return nlohmann::json::parse(in);
  }
  testing::ScratchDir scratch_{"revdmp_ceres_cli"};
  std::string dir_ = scratch_.path();
};

TEST_F(CeresFitCli, BadOptionValuesAreRefused) {
  ExpectRefused("--fit ceres", "--fit: unknown value 'ceres' (valid: lwr, ls, ceres-target, ceres-trajectory)");
  ExpectRefused("--fit ceres-trajectory --threads 0", "--threads: num_threads = 0. Violated constraint: num_threads > 0");
  ExpectRefused("--fit ceres-trajectory --fit-iterations -1", "--fit-iterations: max_num_iterations = -1");
  ExpectRefused("--fit ceres-target --fit-regularisation -1e-3", "--fit-regularisation: regularisation = -0.001");
  ExpectRefused("--fit ceres-target --fit-free weights,heights", "--fit-free: 'weights,heights'");
  ExpectRefused("--fit ceres-target --fit-linear-solver ITERATIVE_SCHUR", "--fit-linear-solver: unknown value");
  ExpectRefused("--fit ceres-target --fit-start ridge", "--fit-start: unknown value 'ridge'");
  ExpectRefused("--fit ceres-trajectory --fit-stall-tolerance 2", "--fit-stall-tolerance: stall_tolerance = 2");
  ExpectRefused("--fit ls --fit-iterations 5", "--fit-iterations applies to the Ceres methods only");
  ExpectRefused("--fit lwr --fit-backward", "--fit-backward applies to the Ceres methods only");
  ExpectRefused("--fit ceres-trajectory --model dmp",
                "model 'dmp': fit method 'ceres-trajectory' is not available (valid: lwr, ls, ceres-target)");
  ExpectRefused("--demos 0,1", "is out of range");
}

TEST_F(CeresFitCli, ModelFileRecordsTheFitAndLoads) {
  CliResult r = RunRevdmp("learn " + Path("demo.csv") + " -o " + Path("m.json") +
                    " --basis 8 --fit ceres-trajectory --fit-free weights,centres --fit-iterations 20 --threads 2");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("fit: ceres-trajectory (trajectory, from ls, free weights,centres)"), std::string::npos) << r.out;
  const nlohmann::json j = ReadJson("m.json");
  ASSERT_TRUE(j.contains("fit")) << j.dump(1);
  const nlohmann::json& f = j["fit"];
  EXPECT_EQ(f["method"], "ceres-trajectory");
  EXPECT_EQ(f["objective"], "trajectory");
  EXPECT_EQ(f["start"], "ls");
  EXPECT_EQ(f["free_parameters"], nlohmann::json({"weights", "centres"}));
  EXPECT_GT(f["iterations"].get<int>(), 0);
  EXPECT_LE(f["final_cost"].get<double>(), f["initial_cost"].get<double>());
  EXPECT_GT(f["time_seconds"].get<double>(), 0.0);
  EXPECT_FALSE(f["termination"].get<std::string>().empty());
  EXPECT_FALSE(f["stages"].empty());
  EXPECT_EQ(j["version"], 1);
  // It loads, and evaluate reports the fit.
  r = RunRevdmp("evaluate " + Path("m.json") + " " + Path("demo.csv"));
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("fit: ceres-trajectory"), std::string::npos) << r.out;
  // A closed-form fit records its method only.
  r = RunRevdmp("learn " + Path("demo.csv") + " -o " + Path("ls.json") + " --basis 8 --fit lwr");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(ReadJson("ls.json")["fit"]["method"], "lwr");
}

TEST_F(CeresFitCli, SeveralDemonstrationsOneModel) {
  REVDMP_REQUIRE_DATA();
  const std::string angle = testing::DataDir() + "/lasa/Angle.mat";
  CliResult r = RunRevdmp("learn " + angle + " --demos 0,1,2 --basis 10 --fit ceres-trajectory --fit-iterations 3 -o " +
                          Path("multi.json"));
  ASSERT_EQ(r.code, 0) << r.out;
  const nlohmann::json j = ReadJson("multi.json");
  EXPECT_EQ(j["fit"]["demonstrations"], 3);
  EXPECT_EQ(j["fit"]["start"], "ls (stacked targets)");
  // Each demonstration is reproduced at its own duration with --lambda auto.
  r = RunRevdmp("evaluate " + Path("multi.json") + " " + angle + " --index 1 --lambda auto");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("at lambda = "), std::string::npos) << r.out;
  r = RunRevdmp("evaluate " + Path("multi.json") + " " + angle + " --lambda -1");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--lambda: '-1' is neither auto nor a finite number > 0"), std::string::npos) << r.out;
  ExpectRefusedOn(angle, "--demos all --fit lwr", "--fit lwr cannot fit several demonstrations");
  ExpectRefusedOn(angle, "--demos 0,0", "--demos: index 0 is given twice");
  ExpectRefusedOn(angle, "--demos 1 --index 2", "--demos and --index exclude each other");
  ExpectRefusedOn(angle, "--demos 7", "--demos: index 7 is out of range: the file has 7 demonstration(s)");
}

TEST_F(CeresFitCli, NoConvergenceWritesTheBestModelMarked) {
  const CliResult r = RunRevdmp("learn " + Path("demo.csv") + " -o " + Path("m.json") +
                          " --basis 8 --fit ceres-target --fit-iterations 1 --fit-stall-tolerance 0");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("warning: the fit did not converge"), std::string::npos) << r.out;
  const nlohmann::json j = ReadJson("m.json");
  EXPECT_EQ(j["fit"]["converged"], false);
  EXPECT_EQ(j["fit"]["termination"], "NO_CONVERGENCE");
}

TEST_F(CeresFitCli, FitReportRefusesBadInputBeforeWork) {
  CliResult r = RunRevdmp("fit-report " + Path("demo.csv") + " -o " + Path("r.csv") + " --methods ls,ceres");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--methods: unknown method 'ceres'"), std::string::npos) << r.out;
  r = RunRevdmp("fit-report " + Path("demo.csv") + " " + Path("missing.csv") + " -o " + Path("r.csv"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("missing.csv"), std::string::npos) << r.out;
  r = RunRevdmp("fit-report " + Path("demo.csv") + " -o " + Path("r.csv") + " --basis 1");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_FALSE(Exists(Path("r.csv")));
  r = RunRevdmp("fit-report " + Path("demo.csv") + " -o " + Path("r.csv") + " --basis 6 --methods ls,ceres-trajectory "
          "--fit-iterations 5 --jobs 2");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream in(Path("r.csv"));
  std::string header, row;
  std::getline(in, header);
  EXPECT_EQ(header,
            "file,model,demo,method,basis,dof,rmse_pct,max_pct,fit_seconds,converged,iterations,fit_error_pct,step_check_pct,"
            "status");
  int rows = 0;
  while (std::getline(in, row)) {
    ++rows;
    EXPECT_NE(row.find(",\"ok\""), std::string::npos) << row;
    // The step check: only for ceres-trajectory (-1 otherwise), a non-negative error there.
    std::vector<std::string> cells;
    std::stringstream ss(row);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    ASSERT_GE(cells.size(), 13u) << row;
    const double check = std::stod(cells[12]);
    if (cells[3] == "ceres-trajectory") EXPECT_GE(check, 0.0) << row;
    else EXPECT_EQ(check, -1.0) << row;
  }
  EXPECT_EQ(rows, 2);
}

}  // namespace
}  // namespace revdmp
