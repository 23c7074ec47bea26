// Banded least squares (learning.hpp): the regression from banded rows
// equals the one from the dense design matrix, bit for bit, for least
// squares and LWR, narrow windows (the banded normal matrix) and wide ones
// (the dense rank update), rows that are empty; the blocked normal matrix
// within the summation error bound of a long-double reference; several
// targets at once equal to one at a time, bit for bit; and LearnRdmp (which
// builds banded rows directly from the basis' window) learns exactly the
// weights of the dense regression on the normalised basis matrix; the
// banded Cholesky factor and solve within Cholesky's backward error bounds.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "model_fixtures.hpp"
#include "revdmp/error.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/rdmp_kernel.hpp"

namespace revdmp {
namespace {

/// K x N rows with a window of `width` consecutive non-zeros sliding along
/// the columns; every 7th row empty.
Eigen::MatrixXd SlidingRows(int K, int N, int width, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.05, 1.0);
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(K, N);
  for (int k = 0; k < K; ++k) {
    if (k % 7 == 3) continue;
    const int lo = std::min(N - width, (k * (N - width + 1)) / K);
    for (int i = 0; i < width; ++i) m(k, lo + i) = u(rng);
  }
  return m;
}

/// The dense K x N matrix of the normalised basis at the phases q (the
/// reference: learning built this before it built banded rows).
Eigen::MatrixXd DenseBasisMatrix(const GaussianBasis& basis, const Eigen::VectorXd& q) {
  Eigen::MatrixXd phi(q.size(), basis.size());
  Eigen::VectorXd row(basis.size());
  for (Eigen::Index k = 0; k < q.size(); ++k) {
    basis.Evaluate(q(k), row);
    phi.row(k) = row.transpose();
  }
  return phi;
}

TEST(BandedRows, RoundTripThroughDense) {
  const Eigen::MatrixXd m = SlidingRows(60, 12, 4, 1);
  const BandedRows b = BandedRows::FromDense(m);
  EXPECT_EQ(b.rows(), 60);
  EXPECT_EQ(b.cols, 12);
  EXPECT_EQ(b.width(3), 0);  // an empty row
  EXPECT_EQ(b.width(4), 4);
  EXPECT_EQ(b.Dense(), m);
}

TEST(BandedRows, RegressionEqualsTheDenseOneBitForBit) {
  for (const int width : {3, 8, 40}) {  // 40 of 50: the dense rank update
    const int K = 400, N = 50;
    const Eigen::MatrixXd phi = SlidingRows(K, N, width, 7u + width);
    Eigen::VectorXd factor(K), target(K);
    for (int k = 0; k < K; ++k) {
      factor(k) = 0.5 + std::sin(0.01 * k) * 0.4;
      target(k) = std::cos(0.03 * k) + 0.1 * k / K;
    }
    for (const RegressionMethod method : {RegressionMethod::kLeastSquares, RegressionMethod::kLwr}) {
      RegressionOptions o;
      o.method = method;
      const SharedPhaseRegression dense(phi, factor, o, "dense");
      const SharedPhaseRegression banded(BandedRows::FromDense(phi), factor, o, "banded");
      const Eigen::VectorXd wd = dense.Fit(1.7, target, "dense"), wb = banded.Fit(1.7, target, "banded");
      EXPECT_EQ(wd, wb) << "width " << width << " " << ToString(method);
      // The prediction is the design times the weights, scaled.
      const Eigen::VectorXd expected = (phi * wb).cwiseProduct(factor) * 1.7;
      EXPECT_LT((banded.Predict(1.7, wb) - expected).cwiseAbs().maxCoeff(), 1e-12 * expected.cwiseAbs().maxCoeff());
    }
  }
}

TEST(BandedRows, NormalMatrixIsWithinTheSummationBound) {
  // G_ij = sum_k f_k^2 Phi_ki Phi_kj, summed in blocks of rows and then over
  // blocks: any order of n products obeys |G - G_exact| <= gamma_n sum_k
  // |f_k^2 Phi_ki Phi_kj| with gamma_n = n u / (1 - n u) (Higham, Accuracy
  // and Stability, 3.1), plus the rounding of each product (u). Checked
  // against a long-double sum (64-bit mantissa: its own error is 2^11 times
  // smaller) for narrow, medium and wide (dense rank update) windows.
  constexpr double u = std::numeric_limits<double>::epsilon() / 2.0;
  for (const int width : {3, 9, 14, 40}) {
    const int K = 1500, N = 50;
    const Eigen::MatrixXd phi = SlidingRows(K, N, width, 31u + width);
    Eigen::VectorXd factor(K);
    for (int k = 0; k < K; ++k) factor(k) = 0.2 + std::abs(std::sin(0.013 * k));
    RegressionOptions o;
    o.method = RegressionMethod::kLeastSquares;
    const Eigen::MatrixXd G = SharedPhaseRegression(phi, factor, o, "test").NormalMatrix();
    const double gamma = (K + 1) * u / (1.0 - (K + 1) * u);
    int checked = 0;
    for (int i = 0; i < N; ++i) {
      for (int j = 0; j < N; ++j) {
        long double exact = 0.0L, magnitude = 0.0L;
        for (int k = 0; k < K; ++k) {
          const long double b = static_cast<long double>(factor(k)) * phi(k, i) * factor(k) * phi(k, j);
          exact += b;
          magnitude += std::fabs(b);
        }
        ASSERT_LE(std::fabs(static_cast<long double>(G(i, j)) - exact), gamma * magnitude + 1e-300)
            << "width " << width << " (" << i << ", " << j << ")";
        checked += magnitude > 0.0L;
      }
    }
    EXPECT_GT(checked, 2 * N) << width;
    EXPECT_EQ(G, G.transpose()) << width;
  }
}

TEST(BandedRows, SeveralTargetsAtOnceEqualOneAtATime) {
  const int K = 700, N = 30;
  for (const RegressionMethod method : {RegressionMethod::kLeastSquares, RegressionMethod::kLwr}) {
    const Eigen::MatrixXd phi = SlidingRows(K, N, 7, 5);
    Eigen::VectorXd factor(K);
    for (int k = 0; k < K; ++k) factor(k) = 0.5 + 0.4 * std::cos(0.02 * k);
    RegressionOptions o;
    o.method = method;
    const SharedPhaseRegression reg(phi, factor, o, "test");
    for (const int M : {1, 3, 4, 6, 9}) {
      Eigen::MatrixXd targets(K, M);
      Eigen::VectorXd amplitudes(M);
      std::vector<std::string> what;
      for (int m = 0; m < M; ++m) {
        for (int k = 0; k < K; ++k) targets(k, m) = std::sin(0.01 * (m + 1) * k) + 0.1 * m;
        amplitudes(m) = 0.5 + m;
        what.push_back("column " + std::to_string(m));
      }
      const Eigen::MatrixXd w = reg.FitMany(amplitudes, targets, what);
      const Eigen::MatrixXd p = reg.PredictMany(amplitudes, w);
      for (int m = 0; m < M; ++m) {
        EXPECT_EQ(Eigen::VectorXd(w.col(m)), reg.Fit(amplitudes(m), targets.col(m), what[static_cast<size_t>(m)]))
            << M << " " << m;
        EXPECT_EQ(Eigen::VectorXd(p.col(m)), reg.Predict(amplitudes(m), w.col(m))) << M << " " << m;
      }
      // A non-finite target is named by its column.
      Eigen::MatrixXd bad = targets;
      bad(K / 2, M - 1) = std::numeric_limits<double>::quiet_NaN();
      try {
        reg.FitMany(amplitudes, bad, what);
        ADD_FAILURE() << "no error";
      } catch (const NumericalError& e) {
        EXPECT_NE(std::string(e.what()).find("column " + std::to_string(M - 1) + ": learning target not finite at sample " +
                                             std::to_string(K / 2 + 1)),
                  std::string::npos)
            << e.what();
      }
    }
  }
}

/// The normal matrix (lower triangle) of sliding rows of `width` columns
/// with a ridge: positive definite, bandwidth width - 1.
Eigen::MatrixXd BandedSpd(int N, int width, unsigned seed) {
  const Eigen::MatrixXd rows = SlidingRows(4 * N + 8, N, width, seed);
  Eigen::MatrixXd g = rows.transpose() * rows;
  g.diagonal().array() += 1e-3 * g.diagonal().mean();
  return g;
}

TEST(BandedCholesky, FactorIsWithinCholeskysBackwardErrorBound) {
  // Higham, Accuracy and Stability (2nd ed.), Thm 10.3: the computed factor
  // satisfies L L' = G + dG with |dG| <= gamma_(n+1) |L| |L'|, n the length
  // of the inner products: at most p + 1 for bandwidth p. The product L L'
  // is formed in long double (its own error 2^11 times smaller).
  constexpr double u = std::numeric_limits<double>::epsilon() / 2.0;
  for (const int N : {1, 5, 50, 120}) {
    for (const int width : {1, 2, 4, 12, N}) {
      if (width > N) continue;
      const int p = width - 1;
      const Eigen::MatrixXd g = BandedSpd(N, width, 3u + N + width);
      BandedCholesky chol;
      ASSERT_TRUE(chol.Factorize(g, p)) << N << " " << width;
      const Eigen::MatrixXd L = chol.L();
      const double gamma = (p + 2) * u / (1.0 - (p + 2) * u);
      for (int i = 0; i < N; ++i) {
        for (int j = 0; j < N; ++j) {
          if (j > i || i - j > p) {
            ASSERT_EQ(L(i, j), 0.0) << "outside the band: " << i << ", " << j;
            continue;
          }
          long double llt = 0.0L, magnitude = 0.0L;
          for (int k = 0; k <= j; ++k) {
            llt += static_cast<long double>(L(i, k)) * L(j, k);
            magnitude += std::fabs(static_cast<long double>(L(i, k)) * L(j, k));
          }
          ASSERT_LE(std::fabs(llt - g(i, j)), gamma * magnitude) << N << " " << width << " (" << i << ", " << j << ")";
        }
      }
    }
  }
}

TEST(BandedCholesky, SolutionIsWithinTheBackwardErrorBoundColumnByColumn) {
  // Thm 10.4: the computed solution solves (G + dG) x = b with |dG| <=
  // gamma_(3n+1) |L| |L'|, n = p + 1 for bandwidth p: the residual b - G x
  // (long double) is at most gamma_(3p+4) (|L| |L'| |x|) element-wise. Each
  // column of a many-column solve is the one-column solve, bit for bit.
  constexpr double u = std::numeric_limits<double>::epsilon() / 2.0;
  std::mt19937 rng(11);
  std::normal_distribution<double> n01;
  for (const int N : {3, 50, 120}) {
    for (const int width : {2, 9, 14}) {
      if (width > N) continue;
      const int p = width - 1;
      const Eigen::MatrixXd g = BandedSpd(N, width, 17u + N + width);
      BandedCholesky chol;
      ASSERT_TRUE(chol.Factorize(g, p));
      const Eigen::MatrixXd absL = chol.L().cwiseAbs();
      const Eigen::MatrixXd bound_matrix = absL * absL.transpose();
      const double gamma = (3 * p + 4) * u / (1.0 - (3 * p + 4) * u);
      const int M = 5;
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> b(N, M);
      for (int i = 0; i < N; ++i)
        for (int c = 0; c < M; ++c) b(i, c) = n01(rng) * (1.0 + i % 3);
      auto x = b;
      chol.Solve(x.data(), M, M);
      for (int c = 0; c < M; ++c) {
        Eigen::VectorXd one = b.col(c);
        chol.Solve(one.data(), 1, 1);
        ASSERT_EQ(one, Eigen::VectorXd(x.col(c))) << "column " << c;
        const Eigen::VectorXd bound = gamma * (bound_matrix * x.col(c).cwiseAbs());
        for (int i = 0; i < N; ++i) {
          long double r = b(i, c);
          for (int k = 0; k < N; ++k) r -= static_cast<long double>(g(std::max(i, k), std::min(i, k))) * x(k, c);
          ASSERT_LE(std::fabs(r), bound(i)) << N << " " << width << " row " << i << " column " << c;
        }
      }
    }
  }
}

TEST(BandedCholesky, RefusesMatricesThatAreNotPositiveDefinite) {
  BandedCholesky chol;
  // A column no row covers: a zero pivot.
  Eigen::MatrixXd g = BandedSpd(20, 4, 5);
  g.row(7).setZero();
  g.col(7).setZero();
  EXPECT_FALSE(chol.Factorize(g, 3));
  // Rank one (x x'): the second pivot is zero up to rounding, far below
  // PivotTolerance(p) g_jj.
  Eigen::VectorXd x(4);
  x << 1.0, 0.3, -2.0, 0.7;
  EXPECT_FALSE(chol.Factorize(x * x.transpose(), 3));
  // Indefinite, and NaN.
  Eigen::Matrix2d indefinite;
  indefinite << 1.0, 2.0, 2.0, 1.0;
  EXPECT_FALSE(chol.Factorize(indefinite, 1));
  Eigen::MatrixXd nan = BandedSpd(6, 2, 9);
  nan(3, 3) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(chol.Factorize(nan, 1));
  // The smallest positive-definite perturbation of the rank-one matrix the
  // tolerance accepts: a pivot of 1e-6 of its diagonal.
  Eigen::MatrixXd nearly = x * x.transpose();
  nearly.diagonal().array() += 1e-6 * nearly.diagonal().array();
  EXPECT_TRUE(chol.Factorize(nearly, 3));
  EXPECT_THROW(chol.Factorize(Eigen::MatrixXd::Identity(3, 4), 1), std::invalid_argument);
}

TEST(BandedRows, LearnRdmpEqualsTheDenseRegressionOnTheBasisMatrix) {
  // The reference: the dense K x N matrix of normalised basis values at the
  // samples' phases and the gating as phase factor, as LearnRdmp did before
  // it built banded rows.
  const Demonstration demo = testing::InsertionDemo();
  for (const RegressionMethod method : {RegressionMethod::kLeastSquares, RegressionMethod::kLwr}) {
    RdmpOptions o;
    o.regression.method = method;
    const RdmpModel m = LearnRdmp(demo, o);
    const int K = demo.samples();
    Eigen::VectorXd gate(K), z(K), s(K);
    for (int k = 0; k < K; ++k) s(k) = m.s_start + m.options.alpha_z * (demo.t(k) - demo.t(0));
    FastGating(m.options, -m.s_start).Values(s.data(), K, z.data(), gate.data());  // as LearnRdmp
    const SharedPhaseRegression ref(DenseBasisMatrix(m.basis, z), gate, m.options.regression, "reference");
    const Eigen::MatrixXd yd = LearningVelocities(demo, m.options.velocities, nullptr, m.options.smoothing);
    for (int j = 0; j < demo.dofs(); ++j) {
      const DofAmplitude& a = m.amplitude[static_cast<size_t>(j)];
      const double kappa = rdmp_kernel::Kappa(m.options.lde_form, a.amplitude, 1.0);
      Eigen::VectorXd target(K);
      for (int k = 0; k < K; ++k) {
        const double y = demo.y(k, j);
        const double L = m.options.alpha_y * kappa * (a.g - y) * (y - a.y0);
        target(k) = yd(k, j) - rdmp_kernel::Flip(m.options.stabilisation, 1.0, y, a.y0, a.g, a.amplitude) * L;
      }
      const Eigen::VectorXd w = ref.Fit(a.amplitude, target, "reference");
      EXPECT_EQ(Eigen::VectorXd(m.w_fwd.row(j).transpose()), w) << "DOF " << j << " " << ToString(method);
    }
  }
}

TEST(BandedRows, LearnDmpEqualsTheDenseRegressionOnTheBasisMatrix) {
  const Demonstration demo = testing::InsertionDemo();
  for (const RegressionMethod method : {RegressionMethod::kLeastSquares, RegressionMethod::kLwr}) {
    DmpOptions o;
    o.regression.method = method;
    const DmpModel m = LearnDmp(demo, o);
    const int K = demo.samples();
    const double tau = m.duration;
    Eigen::VectorXd xs(K);  // std::exp per sample, as LearnDmp (Eigen's packet exp may differ in the last bit)
    for (int k = 0; k < K; ++k) xs(k) = std::exp(-m.alpha_x * (demo.t(k) - demo.t(0)) / tau);
    const SharedPhaseRegression ref(DenseBasisMatrix(m.basis, xs), xs, m.options.regression, "reference");
    const Eigen::MatrixXd yd = LearningVelocities(demo, m.options.velocities, nullptr, m.options.smoothing);
    const Eigen::MatrixXd ydd = SmoothedDerivative(demo.t, yd, m.options.smoothing);
    for (int j = 0; j < demo.dofs(); ++j) {
      const DofAmplitude& a = m.amplitude[static_cast<size_t>(j)];
      Eigen::VectorXd target(K);
      for (int k = 0; k < K; ++k)
        target(k) = tau * tau * ydd(k, j) - m.options.alpha_y * (m.options.beta_y * (a.g - demo.y(k, j)) - tau * yd(k, j));
      EXPECT_EQ(Eigen::VectorXd(m.w.row(j).transpose()), ref.Fit(a.amplitude, target, "reference"))
          << "DOF " << j << " " << ToString(method);
    }
  }
}

}  // namespace
}  // namespace revdmp
