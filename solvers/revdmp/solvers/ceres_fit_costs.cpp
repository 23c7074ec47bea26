// Residuals of the Ceres fits: the non-template parts. See ceres_fit_costs.hpp.
#include "revdmp/solvers/ceres_fit_costs.hpp"

#include <Eigen/Cholesky>
#include <Eigen/QR>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "revdmp/error.hpp"

namespace revdmp::ceres_fit {

double InverseSoftplus(double v) {
  // log(e^v - 1) = v + log(1 - e^-v), the second form for large v.
  if (v > 30.0) return v + std::log(-std::expm1(-v));
  return std::log(std::expm1(v));
}

long StepsFor(double span, double max_step) {
  if (!(max_step > 0.0)) return 1;
  return std::max(1L, static_cast<long>(std::ceil(span / max_step * (1.0 - 1e-12))));
}

namespace {

double MarginFor(int N) { return N > 1 ? 0.5 / (N - 1) : 0.5; }

}  // namespace

BasisParametrisation RdmpBasisParametrisation(const RdmpModel& model) {
  BasisParametrisation b;
  b.phase = BasisParametrisation::Phase::kRdmp;
  b.N = model.basis.size();
  // The phase covers s in [s_start, s_start + alpha_z T] over the demonstrated
  // duration (= [-s_end, s_end] when alpha_z is the default).
  b.s_start = model.s_start;
  b.s_end = model.s_start + model.options.alpha_z * model.duration;
  b.margin = MarginFor(b.N);
  return b;
}

BasisParametrisation DmpBasisParametrisation(const DmpModel& model) {
  BasisParametrisation b;
  b.phase = BasisParametrisation::Phase::kDmp;
  b.N = model.basis.size();
  b.alpha_x = model.alpha_x;  // x(t) = exp(-alpha_x t / tau), tau = T
  b.margin = MarginFor(b.N);
  return b;
}

void BasisParametrisation::FromBasis(const GaussianBasis& basis, std::vector<double>* u, std::vector<double>* ell) {
  if (basis.size() != N)
    throw InputError("basis parametrisation: expected " + std::to_string(N) + " basis functions, got " +
                     std::to_string(basis.size()));
  std::vector<double> theta(static_cast<size_t>(N));
  for (int i = 0; i < N; ++i) {
    const double c = basis.centres()(i);
    double th;
    if (phase == Phase::kRdmp) {
      th = (std::atanh(c) - s_start) / (s_end - s_start);
    } else {
      th = -std::log(c) / alpha_x;
    }
    if (!std::isfinite(th)) throw InputError("basis centre " + std::to_string(i) + " = " + std::to_string(c) + " is not a phase value");
    theta[static_cast<size_t>(i)] = th;
  }
  for (int i = 0; i < N; ++i) {
    const double lo = i == 0 ? -margin : theta[static_cast<size_t>(i - 1)];
    const double hi = i + 1 == N ? 1.0 + margin : theta[static_cast<size_t>(i + 1)];
    const double th = theta[static_cast<size_t>(i)];
    if (!(th > lo && th < hi)) {
      std::ostringstream os;
      os << "basis centre " << i << " lies at time fraction " << th
         << ": the Ceres fit needs the centres strictly ordered in time inside (" << -margin << ", " << 1.0 + margin
         << ") (the demonstrated interval and half a spacing beyond)";
      throw InputError(os.str());
    }
  }
  u->assign(static_cast<size_t>(N), 0.0);
  ell->assign(static_cast<size_t>(N), 0.0);
  u0 = InverseSoftplus(theta[0] + margin);
  for (int k = 1; k <= N; ++k) {
    const double d = k < N ? theta[static_cast<size_t>(k)] - theta[static_cast<size_t>(k - 1)]
                           : 1.0 + margin - theta[static_cast<size_t>(N - 1)];
    (*u)[static_cast<size_t>(k - 1)] = InverseSoftplus(d);
  }
  for (int i = 0; i < N; ++i) {
    const double d = MapDerivative(theta[static_cast<size_t>(i)]);
    (*ell)[static_cast<size_t>(i)] = std::log(basis.widths()(i) * d * d);
  }
}

GaussianBasis BasisParametrisation::ToBasis(const double* u, const double* ell) const {
  Eigen::VectorXd theta(N), c(N), h(N);
  Evaluate(u, ell, theta.data(), c.data(), h.data());
  return GaussianBasis(c, h);
}

void NonFiniteLog::Record(const std::string& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (set_.load(std::memory_order_relaxed)) return;
  message_ = message;
  set_.store(true, std::memory_order_release);
}

std::string NonFiniteLog::message() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return message_;
}

namespace detail {

std::string SampleMessage(const char* what, const std::string& dof, const std::string& source, int sample, double t) {
  std::ostringstream os;
  os << "non-finite " << what << " (a NaN or infinity in the residual or its derivatives) at DOF '" << dof << "' of "
     << source << ", sample " << sample << " (0-based";
  if (t >= 0.0) os << ", t = " << t << " s";
  os << "): the fit is stopped";
  return os.str();
}

}  // namespace detail

RdmpTargetFunctor::RdmpTargetFunctor(RdmpDofProblem problem, bool reverse) : pb_(std::move(problem)), reverse_(reverse) {
  const bool two = pb_.sub->options.forcing_terms == ForcingTerms::kTwo;
  for (const auto& d : pb_.series) num_residuals_ += static_cast<int>(d.t.size());
  // r = e / ((range / T) sqrt(n D)), n = both parts' residuals: the weight of
  // a demonstration is T / (range sqrt(n D)).
  const int n = num_residuals_ * (two ? 2 : 1);
  weight_scale_ = pb_.sub->duration / std::sqrt(static_cast<double>(n) * pb_.total_dofs);
}

RdmpTrajectoryFunctor::RdmpTrajectoryFunctor(RdmpDofProblem problem, bool backward, double max_step)
    : pb_(std::move(problem)), backward_(backward), max_step_(max_step) {
  layout_.has_rev = backward_ && pb_.sub->options.forcing_terms == ForcingTerms::kTwo;
  for (const auto& d : pb_.series) {
    const int K = static_cast<int>(d.t.size());
    num_residuals_ += K + (backward_ ? K - 1 : 0);
  }
  weight_scale_ = 1.0 / std::sqrt(static_cast<double>(num_residuals_) * pb_.total_dofs);
}

DmpTargetFunctor::DmpTargetFunctor(BasisParametrisation basis, std::vector<double> phase, std::vector<double> target,
                                   double amplitude, double range, int total_dofs, std::string dof_name,
                                   std::string source, std::shared_ptr<NonFiniteLog> log)
    : basis_(std::move(basis)),
      phase_(std::move(phase)),
      target_(std::move(target)),
      amplitude_(amplitude),
      dof_name_(std::move(dof_name)),
      source_(std::move(source)),
      log_(std::move(log)) {
  weight_ = 1.0 / (range * std::sqrt(static_cast<double>(target_.size()) * total_dofs));
}


// ---------------------------------------------------------------------------
// RdmpDofCost
// ---------------------------------------------------------------------------

RdmpDofCost::RdmpDofCost(Kind kind, RdmpDofProblem problem, bool backward, double max_step, bool reverse)
    : kind_(kind),
      pb_(std::move(problem)),
      backward_(kind == Kind::kTrajectory && backward),
      reverse_(kind == Kind::kTarget && reverse),
      max_step_(max_step) {
  const RdmpModel& sub = *pb_.sub;
  const int N = pb_.basis.N;
  two_terms_ = sub.options.forcing_terms == ForcingTerms::kTwo;
  layout_.has_rev = two_terms_ && backward_;
  int normalisation = 0;
  for (const auto& d : pb_.series) {
    const int K = static_cast<int>(d.t.size());
    if (kind_ == Kind::kTarget) {
      num_res_ += K;
      normalisation += K * (two_terms_ ? 2 : 1);
    } else {
      num_res_ += K + (backward_ ? K - 1 : 0);
      normalisation = num_res_;
    }
  }
  weight_scale_ = (kind_ == Kind::kTarget ? sub.duration : 1.0) / std::sqrt(static_cast<double>(normalisation) * pb_.total_dofs);
  set_num_residuals(num_res_);
  for (int b = 0; b < layout_.num_blocks(); ++b) mutable_parameter_block_sizes()->push_back(N);
  if (kind_ == Kind::kTarget) {
    BuildShells();
    target_values_ = std::make_unique<RdmpTargetFunctor>(pb_, reverse_);
    return;
  }
  trajectory_values_ = std::make_unique<RdmpTrajectoryFunctor>(pb_, backward_, max_step_);
  // The stage phases of every RK4 step, with Rk4Step's arithmetic (the phase
  // rate lambda alpha_z is constant), and what the kernel computes from them.
  const RdmpOptions& o = sub.options;
  const auto end = MakeGatingEnd(o.gating_support, -sub.s_start);
  for (const DofSeries& d : pb_.series) {
    std::vector<StagePhase> st;
    double s = sub.s_start;
    auto stage = [&](double sq) {
      StagePhase ph;
      PhaseOfState(sq, &ph.z, &ph.w);
      ph.v = rdmp_kernel::GatingAt(end, sq, ph.z, ph.w, o.gating_m);
      st.push_back(ph);
    };
    auto advance = [&](double lambda, double span) {
      const long n = StepsFor(span, max_step_);
      const double hs = span / static_cast<double>(n);
      const double rate = lambda * o.alpha_z;
      for (long i = 0; i < n; ++i) {
        stage(s);
        stage(s + (0.5 * hs) * rate);  // stages 2 and 3
        stage(s + hs * rate);
        s = s + (hs / 6.0) * (rate + 2.0 * rate + 2.0 * rate + rate);
      }
    };
    const int K = static_cast<int>(d.t.size());
    for (int k = 1; k < K; ++k) advance(d.lambda, d.t[static_cast<size_t>(k)] - d.t[static_cast<size_t>(k - 1)]);
    if (backward_)
      for (int k = K - 2; k >= 0; --k) advance(-d.lambda, d.t[static_cast<size_t>(k + 1)] - d.t[static_cast<size_t>(k)]);
    stages_.push_back(std::move(st));
  }
}

void RdmpDofCost::BuildShells() {
  // The sub-model with W basis functions (the kernel takes the values from
  // its Params; only the size is the shell's).
  const RdmpModel& sub = *pb_.sub;
  const int N = pb_.basis.N;
  for (int W = 1; W <= N; ++W) {
    auto m = std::make_shared<RdmpModel>(sub);
    Eigen::VectorXd c(W);
    for (int i = 0; i < W; ++i) c(i) = W > 1 ? -0.5 + static_cast<double>(i) / (W - 1) : 0.0;
    m->basis = GaussianBasis::FromCentres(c);
    m->options.basis_count = W;
    m->w_fwd = Eigen::MatrixXd::Zero(1, W);
    m->w_rev = Eigen::MatrixXd::Zero(1, W);
    shells_.push_back(std::move(m));
  }
}

void RdmpDofCost::UseJetSensitivities(bool on) {
  jets_ = on;
  if (on && shells_.empty()) BuildShells();
}

double RdmpDofCost::StageRate(const StagePhase& ph, double lambda, const DofMap& map, double y, double f, double* a,
                              double* b) const {
  // rdmp_kernel::Derivatives for the one DOF of the sub-model, its phase part
  // from the table: the same functions on the same values.
  const RdmpModel& m = *pb_.sub;
  const RdmpOptions& o = m.options;
  const DofAmplitude& amp = m.amplitude[0];
  const double cl = o.speed_scales_forcing ? lambda : 1.0;
  const double sigma = 0.5 * (1.0 + ph.z);
  const double offset_rate = lambda * o.alpha_z * 0.5 * ph.w;
  const double kappa_alpha = o.alpha_y * rdmp_kernel::Kappa(o.lde_form, amp.amplitude, map.S);
  const double rate = rdmp_kernel::DofRate(o.stabilisation, lambda, amp, map, 1.0 / map.S, kappa_alpha, y, sigma,
                                           cl * (f * ph.v * amp.amplitude), offset_rate);
  if (a) {
    using J2 = ceres::Jet<double, 2>;
    const J2 yj(y, 0), fj(f, 1);
    const J2 rj = rdmp_kernel::DofRate(o.stabilisation, lambda, amp, map, 1.0 / map.S, kappa_alpha, yj, J2(sigma),
                                       cl * (fj * ph.v * amp.amplitude), J2(offset_rate));
    *a = rj.v[0];
    *b = rj.v[1];
  }
  return rate;
}

bool RdmpDofCost::Rollout(const double* c, const double* h, const double* wf, const double* wr, double* r) const {
  int ri = 0;
  for (size_t si = 0; si < pb_.series.size(); ++si) {
    const DofSeries& d = pb_.series[si];
    const StagePhase* ph = stages_[si].data();
    const double wt = weight_scale_ / d.range;
    const int K = static_cast<int>(d.t.size());
    double y = d.map.y0;
    auto emit = [&](int k, const char* what) {
      r[ri] = (y - d.y[static_cast<size_t>(k)]) * wt;
      if (!std::isfinite(r[ri])) {
        pb_.log->Record(detail::SampleMessage(what, pb_.dof_name, d.source, k, d.t[static_cast<size_t>(k)]));
        return false;
      }
      ++ri;
      return true;
    };
    auto advance = [&](double lambda, double span) {
      const long n = StepsFor(span, max_step_);
      const double hs = span / static_cast<double>(n);
      const double* w = two_terms_ && lambda < 0.0 ? wr : wf;
      for (long st = 0; st < n; ++st, ph += 3) Step(lambda, d.map, c, h, w, nullptr, hs, ph, &y, nullptr, nullptr);
    };
    if (!emit(0, "forward rollout")) return false;
    for (int k = 1; k < K; ++k) {
      advance(d.lambda, d.t[static_cast<size_t>(k)] - d.t[static_cast<size_t>(k - 1)]);
      if (!emit(k, "forward rollout")) return false;
    }
    if (backward_) {
      for (int k = K - 2; k >= 0; --k) {
        advance(-d.lambda, d.t[static_cast<size_t>(k + 1)] - d.t[static_cast<size_t>(k)]);
        if (!emit(k, "backward rollout")) return false;
      }
    }
  }
  return true;
}

RdmpDofCost::Stats RdmpDofCost::last_stats() const {
  std::lock_guard<std::mutex> lock(stats_mutex_);
  return stats_;
}

void RdmpDofCost::Window(const double* c, const double* h, const double* z, int nz, int* lo, int* hi) const {
  const int N = pb_.basis.N;
  int a = N, b = -1;
  for (int q = 0; q < nz; ++q) {
    double emin = INFINITY;
    for (int i = 0; i < N; ++i) emin = std::min(emin, h[i] * (z[q] - c[i]) * (z[q] - c[i]));
    for (int i = 0; i < N; ++i) {
      if (h[i] * (z[q] - c[i]) * (z[q] - c[i]) - emin <= kWindowExponent) {
        a = std::min(a, i);
        b = std::max(b, i);
      }
    }
  }
  if (b < 0) {  // non-finite phase or parameters: all of them
    a = 0;
    b = N - 1;
  }
  *lo = a;
  *hi = b;
}

template <int S>
void RdmpDofCost::DerivsChunk(bool step, double lambda, const DofMap& map, const double* c, const double* h,
                              const double* w, int lo, int hi, const Seed* seeds, int n, double dt, const double x[2],
                              double* A, double* B) const {
  using J = ceres::Jet<double, S>;
  const int W = hi - lo + 1;
  const RdmpModel& shell = *shells_[static_cast<size_t>(W - 1)];
  // Per-thread scratch, sized once (Ceres evaluates blocks on several threads).
  thread_local std::vector<J> cJ, hJ, wJ, phi;
  if (cJ.size() < static_cast<size_t>(W)) {
    cJ.resize(static_cast<size_t>(W));
    hJ.resize(cJ.size());
    wJ.resize(cJ.size());
    phi.resize(cJ.size());
  }
  for (int i = 0; i < W; ++i) {
    cJ[static_cast<size_t>(i)] = J(c[lo + i]);
    hJ[static_cast<size_t>(i)] = J(h[lo + i]);
    wJ[static_cast<size_t>(i)] = J(w[lo + i]);
  }
  const int off = step ? 1 : 0;
  for (int d = 0; d < n; ++d) {
    std::vector<J>& arr = seeds[d].kind == 0 ? wJ : (seeds[d].kind == 1 ? cJ : hJ);  // NOLINT
    arr[static_cast<size_t>(seeds[d].index - lo)].v[off + d] = 1.0;
  }
  rdmp_kernel::Params<J> P;
  P.centres = cJ.data();
  P.widths = hJ.data();
  P.weights_fwd = wJ.data();
  P.weights_rev = wJ.data();
  P.alpha_y = J(shell.options.alpha_y);
  P.alpha_z = J(shell.options.alpha_z);
  P.gating_m = J(shell.options.gating_m);
  J xs[2] = {J(x[0]), J(x[1])};
  if (step) {
    xs[1].v[0] = 1.0;
    J k1[2], k2[2], k3[2], k4[2], tmp[2];
    Rk4Step(shell, &map, lambda, P, dt, xs, k1, k2, k3, k4, tmp, phi.data());
    *A = xs[1].v[0];
    for (int d = 0; d < n; ++d) B[d] = xs[1].v[1 + d];
  } else {
    J xd[2];
    KernelDerivatives(shell, &map, lambda, P, xs, xd, phi.data());
    for (int d = 0; d < n; ++d) B[d] = xd[1].v[d];
  }
}

void RdmpDofCost::Step(double lambda, const DofMap& map, const double* c, const double* h, const double* w,
                       const std::vector<Seed>* seeds, double dt, const StagePhase* ph, double* y, double* A,
                       double* B) const {
  const int N = pb_.basis.N;
  const int n = seeds ? static_cast<int>(seeds->size()) : 0;
  thread_local std::vector<double> phi, Bq, Bprev;
  phi.resize(static_cast<size_t>(N));
  Bq.resize(static_cast<size_t>(n));
  Bprev.assign(static_cast<size_t>(n), 0.0);
  // RK4 with Rk4Step's arithmetic; stage q: k_q = F(s_q, y_q, f_q). With
  // a_q = dF/dy and b_q = dF/df at the stage (StageRate), and g_q = df/dtheta
  // (the basis, analytic), dk_q/dtheta = a_q dy_q/dtheta + b_q g_q. Writing dk_q = A_q sigma + B_q:
  //   dy_1 = sigma, dy_2 = sigma + h/2 dk_1, dy_3 = sigma + h/2 dk_2, dy_4 = sigma + h dk_3
  //   A = 1 + h/6 (A_1 + 2 A_2 + 2 A_3 + A_4),  B = h/6 (B_1 + 2 B_2 + 2 B_3 + B_4).
  const double frac[4] = {0.0, 0.5, 0.5, 1.0};  // y_q = y + frac_q h k_{q-1}
  const double wq[4] = {1.0, 2.0, 2.0, 1.0};
  double Aprev = 0.0, Asum = 0.0, kq[4], f = 0.0;
  std::fill(B, B + n, 0.0);
  for (int q = 0; q < 4; ++q) {
    const double y_stage = q == 0 ? *y : *y + (frac[q] * dt) * kq[q - 1];
    const StagePhase& pq = ph[q == 0 ? 0 : q == 3 ? 2 : 1];
    if (q != 2) {  // stages 2 and 3 share their phase: phi and f are kept
      NormalisedGaussianWeights(c, h, N, pq.z, phi.data());
      f = 0.0;
      for (int i = 0; i < N; ++i) f += w[i] * phi[static_cast<size_t>(i)];
    }
    double a, b;
    kq[q] = StageRate(pq, lambda, map, y_stage, f, A ? &a : nullptr, &b);
    if (!A) continue;
    // dy_q = (1 + frac h A_{q-1}) sigma + frac h B_{q-1}
    const double Aq = a * (1.0 + frac[q] * dt * Aprev);
    for (int d = 0; d < n; ++d) {
      const Seed& sd = (*seeds)[static_cast<size_t>(d)];
      const int i = sd.index;
      const double p = phi[static_cast<size_t>(i)];
      double g;  // df/dtheta: dPhi_i/dtheta_i = Phi_i (1 - Phi_i) dlog psi_i, the others -Phi_k Phi_i dlog psi_i
      if (sd.kind == 0) g = p;
      else {
        const double dz = pq.z - c[i];
        g = p * (w[i] - f) * (sd.kind == 1 ? 2.0 * h[i] * dz : -dz * dz);
      }
      Bq[static_cast<size_t>(d)] = a * (frac[q] * dt) * Bprev[static_cast<size_t>(d)] + b * g;
      B[d] += wq[q] * Bq[static_cast<size_t>(d)];
    }
    Asum += wq[q] * Aq;
    Aprev = Aq;
    std::swap(Bq, Bprev);
  }
  *y = *y + (dt / 6.0) * (kq[0] + 2.0 * kq[1] + 2.0 * kq[2] + kq[3]);
  if (!A) return;
  *A = 1.0 + (dt / 6.0) * Asum;
  for (int d = 0; d < n; ++d) B[d] *= dt / 6.0;
}

void RdmpDofCost::Derivs(bool step, double lambda, const DofMap& map, const double* c, const double* h,
                         const double* w, int lo, int hi, const std::vector<Seed>& seeds, double dt, const double x[2],
                         double* A, double* B) const {
  const int off = step ? 1 : 0;
  const int n = static_cast<int>(seeds.size());
  const int need = n + off;
  int S = need <= 8 ? 8 : need <= 16 ? 16 : need <= 24 ? 24 : need <= 32 ? 32 : 48;
  const int per = S - off;
  *A = 0.0;
  if (n == 0 && step) {
    DerivsChunk<8>(step, lambda, map, c, h, w, lo, hi, seeds.data(), 0, dt, x, A, B);
    return;
  }
  for (int first = 0; first < n; first += per) {
    const int m = std::min(per, n - first);
    switch (S) {
      case 8: DerivsChunk<8>(step, lambda, map, c, h, w, lo, hi, seeds.data() + first, m, dt, x, A, B + first); break;
      case 16: DerivsChunk<16>(step, lambda, map, c, h, w, lo, hi, seeds.data() + first, m, dt, x, A, B + first); break;
      case 24: DerivsChunk<24>(step, lambda, map, c, h, w, lo, hi, seeds.data() + first, m, dt, x, A, B + first); break;
      case 32: DerivsChunk<32>(step, lambda, map, c, h, w, lo, hi, seeds.data() + first, m, dt, x, A, B + first); break;
      default: DerivsChunk<48>(step, lambda, map, c, h, w, lo, hi, seeds.data() + first, m, dt, x, A, B + first); break;
    }
  }
}

namespace {

/// The Jacobian with respect to u (row-major, rows x N) from J (row-major,
/// columns [w_fwd | w_rev | c | h], N each): J_u = (J_c diag(dc/dtheta) +
/// J_h diag(dh/dtheta)) dtheta/du, since c_i and h_i depend on u only through
/// theta_i. With that_i = (theta_i + m)/(1 + 2m) = cum_i/total (the centre's
/// share of the increments) and a_k = (1 + 2m) softplus'(u_k)/total,
///   dtheta_i/du_k = a_k ([k < i] - that_i),
/// so column k is a_k (sum_{i > k} M_i - sum_i that_i M_i), M = the bracket
/// above: O(rows N) instead of the O(rows N^2) product with dc/du and dh/du
/// (the tests compare the whole Jacobian with plain automatic differentiation).
void ChainToIncrements(const BasisParametrisation& bp, const double* u, const double* ell, const double* theta,
                       const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& J, int N,
                       double* out) {
  using J1 = ceres::Jet<double, 1>;
  std::vector<double> dc(static_cast<size_t>(N)), dh(dc.size()), that(dc.size()), a(dc.size());
  double total = Softplus(bp.u0);
  for (int k = 0; k < N; ++k) total += Softplus(u[k]);
  for (int i = 0; i < N; ++i) {
    const J1 th(theta[i], 0);
    dc[static_cast<size_t>(i)] = bp.Map(th).v[0];
    const J1 d = bp.MapDerivative(th);
    dh[static_cast<size_t>(i)] = (exp(J1(ell[i])) / (d * d)).v[0];
    that[static_cast<size_t>(i)] = (theta[i] + bp.margin) / (1.0 + 2.0 * bp.margin);
    const double uk = u[i];  // softplus'(u) = 1 / (1 + e^-u)
    const double sig = uk > 0.0 ? 1.0 / (1.0 + std::exp(-uk)) : std::exp(uk) / (1.0 + std::exp(uk));
    a[static_cast<size_t>(i)] = (1.0 + 2.0 * bp.margin) * sig / total;
  }
  const Eigen::Index rows = J.rows();
  std::vector<double> m(static_cast<size_t>(N));
  for (Eigen::Index n = 0; n < rows; ++n) {
    const double* jc = J.row(n).data() + 2 * N;
    const double* jh = jc + N;
    double mean = 0.0;
    for (int i = 0; i < N; ++i) {
      m[static_cast<size_t>(i)] = jc[i] * dc[static_cast<size_t>(i)] + jh[i] * dh[static_cast<size_t>(i)];
      mean += that[static_cast<size_t>(i)] * m[static_cast<size_t>(i)];
    }
    double* o = out + n * N;
    double suffix = 0.0;  // sum_{i > k} M_i
    for (int k = N - 1; k >= 0; --k) {
      o[k] = a[static_cast<size_t>(k)] * (suffix - mean);
      suffix += m[static_cast<size_t>(k)];
    }
  }
}

}  // namespace

bool RdmpDofCost::WithJacobian(const double* c, const double* h, const double* wf, const double* wr, double* r,
                               Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>* Jm,
                               bool seed_w_fwd, bool seed_w_rev, bool seed_c, bool seed_h) const {
  const RdmpModel& sub = *pb_.sub;
  const int N = pb_.basis.N;
  Jm->setZero(num_res_, 4 * N);
  rdmp_kernel::Params<double> P;
  P.centres = c;
  P.widths = h;
  P.weights_fwd = wf;
  P.weights_rev = wr;
  P.alpha_y = sub.options.alpha_y;
  P.alpha_z = sub.options.alpha_z;
  P.gating_m = sub.options.gating_m;
  std::vector<double> phi(static_cast<size_t>(N)), B;
  std::vector<Seed> seeds;
  Eigen::VectorXd sens(4 * N);
  long jet_steps = 0;
  int max_window = 0;
  auto make_seeds = [&](int lo, int hi, bool rev_set) {
    seeds.clear();
    const bool sw = rev_set ? seed_w_rev : seed_w_fwd;
    for (int i = lo; i <= hi; ++i) {
      if (sw) seeds.push_back({0, i, (rev_set ? N : 0) + i});
      if (seed_c) seeds.push_back({1, i, 2 * N + i});
      if (seed_h) seeds.push_back({2, i, 3 * N + i});
    }
    B.resize(seeds.size());
    max_window = std::max(max_window, hi - lo + 1);
  };
  auto check_row = [&](int ri, const DofSeries& d, int k, const char* what) {
    if (Jm->row(ri).allFinite()) return true;
    pb_.log->Record(detail::SampleMessage(what, pb_.dof_name, d.source, k, d.t[static_cast<size_t>(k)]));
    return false;
  };
  int ri = 0;
  for (const DofSeries& d : pb_.series) {
    const double wt = weight_scale_ / d.range;
    const int K = static_cast<int>(d.t.size());
    if (kind_ == Kind::kTarget) {
      for (int k = 0; k < K; ++k) {
        const double x[2] = {sub.s_start + d.lambda * sub.options.alpha_z * d.t[static_cast<size_t>(k)], d.y[static_cast<size_t>(k)]};
        int lo, hi;
        const double z = std::tanh(x[0]);
        Window(c, h, &z, 1, &lo, &hi);
        // The part's weights are in the w_fwd slot (block 0).
        make_seeds(lo, hi, false);
        double A;
        Derivs(false, reverse_ ? -d.lambda : d.lambda, d.map, c, h, wf, lo, hi, seeds, 0.0, x, &A, B.data());
        ++jet_steps;
        for (size_t q = 0; q < seeds.size(); ++q) (*Jm)(ri, seeds[q].dir) = -B[q] * wt;
        if (!check_row(ri, d, k, reverse_ ? "derivative of the reverse target residual (22)" : "derivative of the forward target residual (22)"))
          return false;
        ++ri;
      }
      continue;
    }
    // Trajectory: values and sensitivities step by step.
    const size_t si = static_cast<size_t>(&d - pb_.series.data());
    const StagePhase* ph = stages_[si].data();
    double x[2] = {sub.s_start, d.map.y0};
    sens.setZero();
    auto emit = [&](int k, const char* what) {
      r[ri] = (x[1] - d.y[static_cast<size_t>(k)]) * wt;
      if (std::isfinite(r[ri])) return true;
      pb_.log->Record(detail::SampleMessage(what, pb_.dof_name, d.source, k, d.t[static_cast<size_t>(k)]));
      return false;
    };
    if (!emit(0, "forward rollout")) return false;
    ++ri;  // sample 0: the start, independent of the parameters
    auto advance = [&](double lambda, double span) {
      const long n = StepsFor(span, max_step_);
      const double hs = span / static_cast<double>(n);
      const bool rev_set = two_terms_ && lambda < 0.0;
      const double* w = rev_set ? wr : wf;
      for (long st = 0; st < n; ++st, ph += 3) {
        const double z[3] = {ph[0].z, ph[1].z, ph[2].z};
        int lo, hi;
        Window(c, h, z, 3, &lo, &hi);
        make_seeds(lo, hi, rev_set);
        double A;
        if (jets_) {
          Derivs(true, lambda, d.map, c, h, w, lo, hi, seeds, hs, x, &A, B.data());
          double k1[2], k2[2], k3[2], k4[2], tmp[2];
          Rk4Step(sub, &d.map, lambda, P, hs, x, k1, k2, k3, k4, tmp, phi.data());
        } else {
          Step(lambda, d.map, c, h, w, &seeds, hs, ph, &x[1], &A, B.data());  // advances y
        }
        ++jet_steps;
        sens *= A;
        for (size_t q = 0; q < seeds.size(); ++q) sens(seeds[q].dir) += B[q];
      }
    };
    for (int k = 1; k < K; ++k) {
      advance(d.lambda, d.t[static_cast<size_t>(k)] - d.t[static_cast<size_t>(k - 1)]);
      if (!emit(k, "forward rollout")) return false;
      Jm->row(ri) = sens.transpose() * wt;
      if (!check_row(ri, d, k, "derivative of the forward rollout")) return false;
      ++ri;
    }
    if (backward_) {
      for (int k = K - 2; k >= 0; --k) {
        advance(-d.lambda, d.t[static_cast<size_t>(k + 1)] - d.t[static_cast<size_t>(k)]);
        if (!emit(k, "backward rollout")) return false;
        Jm->row(ri) = sens.transpose() * wt;
        if (!check_row(ri, d, k, "derivative of the backward rollout")) return false;
        ++ri;
      }
    }
  }
  std::lock_guard<std::mutex> lock(stats_mutex_);
  stats_.max_window = max_window;
  stats_.jet_steps = jet_steps;
  return true;
}

bool RdmpDofCost::Evaluate(double const* const* p, double* r, double** jacobians) const {
  const int N = pb_.basis.N;
  const int iu = layout_.u_index(), il = layout_.ell_index();
  const bool jw = jacobians && jacobians[0] != nullptr;
  const bool jr = jacobians && layout_.has_rev && jacobians[1] != nullptr;
  const bool ju = jacobians && jacobians[iu] != nullptr, jl = jacobians && jacobians[il] != nullptr;
  const bool any = jw || jr || ju || jl;
  // Target values: the reference functor in double. Trajectory values: the
  // rollout on the phase table (Rollout, or WithJacobian with the
  // sensitivities), the functor's arithmetic to the bit (tested).
  if (kind_ == Kind::kTarget) {
    if (!(*target_values_)(p, r)) return false;
    if (!any) return true;
  }
  std::vector<double> theta(static_cast<size_t>(N)), c(theta.size()), h(theta.size());
  pb_.basis.Evaluate(p[iu], p[il], theta.data(), c.data(), h.data());
  const double* wf = p[0];
  const double* wr = layout_.has_rev ? p[1] : p[0];
  if (!any) return Rollout(c.data(), h.data(), wf, wr, r);
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> Jm;
  if (!WithJacobian(c.data(), h.data(), wf, wr, r, &Jm, jw, jr, ju, ju || jl)) return false;
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  if (jw) Eigen::Map<RowMat>(jacobians[0], num_res_, N) = Jm.middleCols(0, N);
  if (jr) Eigen::Map<RowMat>(jacobians[1], num_res_, N) = Jm.middleCols(N, N);
  if (ju) {
    ChainToIncrements(pb_.basis, p[iu], p[il], theta.data(), Jm, N, jacobians[iu]);
  }
  if (jl) {
    // h_i = exp(ell_i) / P'(theta_i)^2 and theta does not depend on ell.
    Eigen::Map<const Eigen::VectorXd> hv(h.data(), N);
    Eigen::Map<RowMat>(jacobians[il], num_res_, N) = Jm.middleCols(3 * N, N) * hv.asDiagonal();
  }
  return true;
}


// ---------------------------------------------------------------------------
// CompressedCost
// ---------------------------------------------------------------------------

namespace {

// R (cols x cols) with R^T R = A^T A and r1 with R^T r1 = A^T r from the
// normal equations: A^T A by one symmetric rank-K update (matrix-product
// speed, K cols^2 flops against Householder QR's 2 K cols^2), factored by the
// pivoted LDL^T, A^T A = P^T L D L^T P, as R = D^(1/2) L^T P and
// r1 = D^(-1/2) L^-1 P A^T r. The cost, gradient and Gauss-Newton matrix the
// block hands Ceres are then those of A and r to round-off: R^T R = A^T A and
// R^T r1 = A^T r (backward-stable factorisation and triangular solve), and
// the last residual sqrt(|r|^2 - |r1|^2) makes |r~| = |r| exactly. It fails
// (false) where that does not hold: a negative pivot (A^T A singular to
// round-off), a zero pivot whose gradient part is not zero, |r1| > |r|, or a
// non-finite value; the caller then uses the QR (docs/formulation.md §8.7).
bool FactorNormalEquations(const Eigen::MatrixXd& A, const Eigen::VectorXd& r, Eigen::MatrixXd* R, Eigen::VectorXd* r1) {
  const Eigen::Index cols = A.cols();
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(cols, cols);
  G.selfadjointView<Eigen::Lower>().rankUpdate(A.transpose());
  const Eigen::LDLT<Eigen::MatrixXd, Eigen::Lower> ldlt(G);
  const Eigen::VectorXd& d = ldlt.vectorD();
  Eigen::VectorXd y = ldlt.transpositionsP() * (A.transpose() * r);
  ldlt.matrixL().solveInPlace(y);
  // L^T P: P = T_{n-1} ... T_0 (the transpositions applied to rows in order),
  // so the columns of L^T take the transpositions in reverse order.
  *R = ldlt.matrixU();
  const auto& t = ldlt.transpositionsP().indices();
  for (Eigen::Index i = cols - 1; i >= 0; --i)
    if (t(i) != i) R->col(i).swap(R->col(t(i)));
  for (Eigen::Index i = 0; i < cols; ++i) {
    if (d(i) > 0.0) {
      const double sd = std::sqrt(d(i));
      R->row(i) *= sd;
      y(i) /= sd;
    } else if (d(i) == 0.0 && y(i) == 0.0) {
      R->row(i).setZero();  // a direction no residual sees (an exactly zero column)
    } else {
      return false;
    }
  }
  *r1 = std::move(y);
  return R->allFinite() && r1->allFinite() && r1->squaredNorm() <= r.squaredNorm();
}

// The same by Householder QR, A = Q [R; 0]: r1 = the first cols entries of
// Q^T r, and r holds Q^T r afterwards (its tail is the rest). A is overwritten.
void QrFactor(Eigen::MatrixXd* A, Eigen::VectorXd* r, Eigen::MatrixXd* R, Eigen::VectorXd* r1) {
  const Eigen::Index cols = A->cols();
  Eigen::HouseholderQR<Eigen::Ref<Eigen::MatrixXd>> qr(*A);  // in place: A holds R and the reflectors
  r->applyOnTheLeft(qr.householderQ().transpose());
  *r1 = r->head(cols);
  *R = A->topRows(cols).triangularView<Eigen::Upper>();
}

}  // namespace

bool CompressedCost::Worthwhile(int num_residuals, const std::vector<int32_t>& block_sizes) {
  int P = 0;
  for (int32_t b : block_sizes) P += b;
  return num_residuals > P + 1;
}

CompressedCost::CompressedCost(ceres::CostFunction* inner) : inner_(inner) {
  for (int32_t b : inner_->parameter_block_sizes()) {
    mutable_parameter_block_sizes()->push_back(b);
    total_ += b;
  }
  if (!Worthwhile(inner_->num_residuals(), inner_->parameter_block_sizes()))
    throw std::logic_error("CompressedCost: a block of " + std::to_string(inner_->num_residuals()) +
                           " residuals and " + std::to_string(total_) + " parameters gains nothing");
  set_num_residuals(total_ + 1);
}

bool CompressedCost::Evaluate(double const* const* p, double* r, double** jacobians) const {
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const int K = inner_->num_residuals();
  const std::vector<int32_t>& sizes = parameter_block_sizes();
  const int nb = static_cast<int>(sizes.size());
  Eigen::VectorXd full(K);
  Eigen::Map<Eigen::VectorXd> out(r, total_ + 1);
  bool any = false;
  if (jacobians) for (int b = 0; b < nb; ++b) any = any || jacobians[b] != nullptr;
  if (!any) {
    if (!inner_->Evaluate(p, full.data(), nullptr)) return false;
    out.setZero();
    out(total_) = full.norm();
    return true;
  }
  // The inner Jacobian blocks Ceres asks for, then their columns side by side.
  std::vector<RowMat> blocks(static_cast<size_t>(nb));
  std::vector<double*> inner_jac(static_cast<size_t>(nb), nullptr);
  int cols = 0;
  for (int b = 0; b < nb; ++b) {
    if (!jacobians[b]) continue;
    blocks[static_cast<size_t>(b)].resize(K, sizes[static_cast<size_t>(b)]);
    inner_jac[static_cast<size_t>(b)] = blocks[static_cast<size_t>(b)].data();
    cols += sizes[static_cast<size_t>(b)];
  }
  if (!inner_->Evaluate(p, full.data(), inner_jac.data())) return false;
  Eigen::MatrixXd A(K, cols);
  for (int b = 0, c = 0; b < nb; ++b) {
    if (!jacobians[b]) continue;
    const int w = sizes[static_cast<size_t>(b)];
    A.middleCols(c, w) = blocks[static_cast<size_t>(b)];
    c += w;
  }
  Eigen::VectorXd r1;
  Eigen::MatrixXd R;
  const bool normal = FactorNormalEquations(A, full, &R, &r1);
  if (!normal) QrFactor(&A, &full, &R, &r1);
  out.setZero();
  out.head(cols) = r1;
  out(total_) = normal ? std::sqrt(full.squaredNorm() - r1.squaredNorm()) : full.tail(K - cols).norm();
  for (int b = 0, c = 0; b < nb; ++b) {
    if (!jacobians[b]) continue;
    const int w = sizes[static_cast<size_t>(b)];
    Eigen::Map<RowMat> J(jacobians[b], total_ + 1, w);
    J.setZero();
    J.topRows(cols) = R.middleCols(c, w);
    c += w;
  }
  if (!normal) fallbacks_.fetch_add(1, std::memory_order_relaxed);
  return true;
}

}  // namespace revdmp::ceres_fit
