// Work-precision data for the Angle rollout (LASA Angle demo 0, 2 DOF,
// 2.45 s; models learned with N = 50, least squares): error against
// right-hand-side evaluations and wall time for
//   CVODE BDF and CVODE Adams at rtol = 1e-3 ... 1e-11 (atol = rtol / 100,
//     the ratio of the defaults 1e-8 / 1e-10),
//   RK4 and forward Euler at several step sizes,
// for the reversible DMP (rdmp) and the classic DMP (dmp).
//
// Outputs: every 10th time stamp of the demonstration (and the last), so
// that a fixed step can be as long as 24.5 ms (IntegrateTo divides each
// output interval into the fewest equal steps no longer than h; the steps
// actually taken are in the `steps` column).
// Error: max over outputs and DOFs of |y - y_ref| / range_j (fraction of
// the DOF's demonstrated range), and the RMS of the same. Reference: CVODE
// BDF at rtol = 1e-12, atol = 1e-14 (its own distance to CVODE Adams at the
// same tolerance is printed to stderr as an estimate of its accuracy).
// Time: median over >= 5 runs of one Rollout() (>= 0.2 s of runs in total).
//
// Usage: revdmp_work_precision [out.csv]   (default: stdout)
// Needs REVDMP_DATA_DIR (lasa/Angle.mat).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "revdmp/workflow/rollout.hpp"
#include "bench_common.hpp"

using namespace revdmp;

namespace {

struct Row {
  std::string model, integrator, param_name;
  double param;
  long rhs, jac, steps;
  double time_us, max_err, rms_err;
};

double Seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

/// Rolls out once for the statistics and the trajectory, then times runs.
Trajectory TimedRollout(MovementSystem& sys, const RolloutOptions& o, double* time_us) {
  Trajectory tr = Rollout(sys, o);
  std::vector<double> times;
  double total = 0.0;
  while (times.size() < 5 || (total < 0.2 && times.size() < 1000)) {
    const auto t0 = std::chrono::steady_clock::now();
    Trajectory t = Rollout(sys, o);
    const double s = Seconds(std::chrono::steady_clock::now() - t0);
    if (t.y.rows() != tr.y.rows()) throw std::runtime_error("inconsistent rollout");
    times.push_back(s);
    total += s;
  }
  std::nth_element(times.begin(), times.begin() + times.size() / 2, times.end());
  *time_us = 1e6 * times[times.size() / 2];
  return tr;
}

void Errors(const Trajectory& tr, const Trajectory& ref, const Eigen::VectorXd& range, double* max_err,
            double* rms_err) {
  double mx = 0.0, ss = 0.0;
  for (Eigen::Index j = 0; j < tr.y.cols(); ++j) {
    const Eigen::ArrayXd d = (tr.y.col(j) - ref.y.col(j)).array().abs() / range(j);
    mx = std::max(mx, d.maxCoeff());
    ss += d.square().sum();
  }
  *max_err = mx;
  *rms_err = std::sqrt(ss / static_cast<double>(tr.y.size()));
}

RolloutOptions Cvode(CvodeOptions::Method m, double rtol, const Eigen::VectorXd& times) {
  RolloutOptions o;
  o.integrator = IntegratorKind::kCvode;
  o.cvode.method = m;
  o.cvode.rtol = rtol;
  o.cvode.atol = rtol * 1e-2;
  o.cvode.max_num_steps = 10000000;
  o.output_times = times;
  return o;
}

RolloutOptions Fixed(IntegratorKind k, double h, const Eigen::VectorXd& times) {
  RolloutOptions o;
  o.integrator = k;
  o.step = h;
  o.output_times = times;
  return o;
}

void Sweep(const std::string& name, MovementSystem& sys, const Eigen::VectorXd& times, const Eigen::VectorXd& range,
           std::vector<Row>* rows) {
  const Trajectory ref = Rollout(sys, Cvode(CvodeOptions::Method::kBdf, 1e-12, times));
  {
    const Trajectory adams = Rollout(sys, Cvode(CvodeOptions::Method::kAdams, 1e-12, times));
    double mx, rms;
    Errors(adams, ref, range, &mx, &rms);
    std::fprintf(stderr, "%s: reference (BDF 1e-12) vs Adams 1e-12: max %.3g of range\n", name.c_str(), mx);
  }
  auto add = [&](const std::string& integ, const std::string& pname, double p, const RolloutOptions& o) {
    Row r{name, integ, pname, p, 0, 0, 0, 0.0, 0.0, 0.0};
    try {
      const Trajectory tr = TimedRollout(sys, o, &r.time_us);
      r.rhs = tr.stats.rhs_evaluations;
      r.jac = tr.stats.jacobian_evaluations;
      r.steps = tr.stats.steps;
      Errors(tr, ref, range, &r.max_err, &r.rms_err);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s %s %s=%g failed: %s\n", name.c_str(), integ.c_str(), pname.c_str(), p, e.what());
      return;
    }
    rows->push_back(r);
    std::fprintf(stderr, "%-5s %-12s %s=%-8g rhs=%-8ld time=%9.1f us  max_err=%.3g\n", name.c_str(), integ.c_str(),
                 pname.c_str(), p, r.rhs, r.time_us, r.max_err);
  };
  for (double rtol : {1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11}) {
    add("cvode-bdf", "rtol", rtol, Cvode(CvodeOptions::Method::kBdf, rtol, times));
    add("cvode-adams", "rtol", rtol, Cvode(CvodeOptions::Method::kAdams, rtol, times));
  }
  for (double h : {0.0245, 0.01, 0.005, 0.002, 0.001, 0.0005, 0.0002, 0.0001})
    add("rk4", "h", h, Fixed(IntegratorKind::kRk4, h, times));
  for (double h : {0.0245, 0.01, 0.005, 0.002, 0.001, 0.0005, 0.0002, 0.0001, 0.00005, 0.00002, 0.00001})
    add("euler", "h", h, Fixed(IntegratorKind::kEuler, h, times));
}

}  // namespace

int main(int argc, char** argv) {
  const Demonstration* demo = bench::LasaDemo("Angle");
  if (!demo) {
    std::fprintf(stderr, "REVDMP_DATA_DIR/lasa/Angle.mat not found (set REVDMP_DATA_DIR)\n");
    return 2;
  }
  // Every 10th time stamp and the last one.
  std::vector<double> tv;
  for (int k = 0; k < demo->samples(); k += 10) tv.push_back(demo->t(k) - demo->t(0));
  if (tv.back() < demo->duration()) tv.push_back(demo->duration());
  const Eigen::VectorXd times = Eigen::Map<Eigen::VectorXd>(tv.data(), static_cast<Eigen::Index>(tv.size()));
  Eigen::VectorXd range(demo->dofs());
  for (int j = 0; j < demo->dofs(); ++j) range(j) = demo->y.col(j).maxCoeff() - demo->y.col(j).minCoeff();

  std::vector<Row> rows;
  const RdmpModel rm = LearnRdmp(*demo, bench::RdmpOpts(50));
  RdmpSystem rs(rm);
  Sweep("rdmp", rs, times, range, &rows);
  const DmpModel dm = LearnDmp(*demo, bench::DmpOpts(50));
  DmpSystem ds(dm);
  Sweep("dmp", ds, times, range, &rows);

  std::ofstream file;
  if (argc > 1) {
    file.open(argv[1]);
    if (!file) {
      std::fprintf(stderr, "cannot write %s\n", argv[1]);
      return 1;
    }
  }
  std::ostream& out = argc > 1 ? file : std::cout;
  out.precision(10);
  out << "model,integrator,param_name,param,rhs,jac,steps,time_us,max_err,rms_err\n";
  for (const Row& r : rows)
    out << r.model << ',' << r.integrator << ',' << r.param_name << ',' << r.param << ',' << r.rhs << ',' << r.jac
        << ',' << r.steps << ',' << r.time_us << ',' << r.max_err << ',' << r.rms_err << '\n';
  return 0;
}
