// Synthetic demonstrations. See synth.hpp.
#include "revdmp/workflow/synth.hpp"

#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

#include "revdmp/io/demo_io.hpp"
#include "revdmp/quaternion.hpp"

namespace revdmp {

namespace {

// Minimum-jerk profile s(u) on u in [0, 1]: 10u^3 - 15u^4 + 6u^5.
double MinJerk(double u) {
  u = std::min(1.0, std::max(0.0, u));
  return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
}

// Standard normal by Box-Muller from a 64-bit engine: the same numbers on
// every platform (std::normal_distribution is implementation-defined).
class Normal {
 public:
  explicit Normal(std::uint64_t seed) : eng_(seed) {}
  double operator()() {
    const double u1 = (static_cast<double>(eng_() >> 11) + 0.5) * 0x1.0p-53;
    const double u2 = (static_cast<double>(eng_() >> 11) + 0.5) * 0x1.0p-53;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }

 private:
  std::mt19937_64 eng_;
};

std::string Fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.6f", v);
  return b;
}

}  // namespace

Demonstration SynthInsertion(std::uint64_t seed, double noise_m) {
  const double rate = 125.0, T = 4.0;
  const int K = static_cast<int>(T * rate) + 1;
  Normal noise(seed);
  Demonstration d;
  d.dof_names = {"x", "y", "z"};
  d.source = "synthetic insertion";
  d.t.resize(K);
  d.y.resize(K, 3);
  for (int k = 0; k < K; ++k) {
    const double t = k / rate, u = t / T;
    d.t(k) = t;
    const double x = 0.40 + 0.15 * MinJerk(u);
    const double y = 0.10 + 0.04 * std::pow(std::sin(M_PI * MinJerk(u)), 2);
    // Descent to 0.14 in the first 80 %, then a slow 2 cm insertion.
    const double z = u < 0.8 ? 0.30 - 0.16 * MinJerk(u / 0.8) : 0.14 - 0.02 * MinJerk((u - 0.8) / 0.2);
    d.y(k, 0) = x + noise_m * noise();
    d.y(k, 1) = y + noise_m * noise();
    d.y(k, 2) = z + noise_m * noise();
  }
  return d;
}

Demonstration SynthPickPlace(std::uint64_t seed, double noise_m) {
  const double T = 3.0;
  const int K = 301;
  Normal noise(seed ^ 0x9e3779b97f4a7c15ULL);
  Demonstration d;
  d.dof_names = {"x", "y"};
  d.source = "synthetic pick-place";
  d.t.resize(K);
  d.y.resize(K, 2);
  for (int k = 0; k < K; ++k) {
    // Jitter of +-2 ms around a 10 ms grid keeps the stamps increasing.
    const double jitter = (k == 0 || k == K - 1) ? 0.0 : 0.002 * std::tanh(noise());
    const double t = T * k / (K - 1) + jitter;
    const double u = t / T;
    d.t(k) = t;
    d.y(k, 0) = -0.20 + 0.35 * MinJerk(u) + noise_m * noise();
    d.y(k, 1) = 0.05 + 0.12 * std::sin(M_PI * MinJerk(u)) + 0.005 * MinJerk(u) + noise_m * noise();
  }
  return d;
}

Demonstration SynthPoseCrossingPi(std::uint64_t seed, double noise_m, double noise_rad) {
  Demonstration d = SynthInsertion(seed, noise_m);
  Normal noise(seed ^ 0x243f6a8885a308d3ULL);
  const int K = d.samples();
  const double T = d.duration();
  const Eigen::Vector3d u = Eigen::Vector3d(0.2, 0.9, 0.3).normalized();
  const Eigen::Vector3d v = Eigen::Vector3d(1.0, 0.0, -0.3).normalized();
  d.y.conservativeResize(K, 6);
  for (int k = 0; k < K; ++k) {
    const double s = MinJerk(d.t(k) / T);
    const Eigen::Vector3d n(noise(), noise(), noise());
    const Quat q = QuatMultiply(QuatMultiply(QuatExp((2.95 + 0.4 * s) * u), QuatExp(0.3 * std::sin(M_PI * s) * v)),
                                QuatExp(noise_rad * n));
    d.y.row(k).tail<3>() = QuatLog(q).transpose();  // the shortest vector: flips at pi
  }
  d.dof_names = {"x", "y", "z", "rx", "ry", "rz"};
  d.source = "synthetic pose crossing pi";
  return d;
}

Demonstration SynthPoseReturn(std::uint64_t seed, double noise_m, double noise_rad) {
  const Demonstration pp = SynthPickPlace(seed, noise_m);
  Normal noise(seed ^ 0x13198a2e03707344ULL);
  const int K = pp.samples();
  const double T = 3.0;
  Demonstration d;
  d.t = pp.t;
  d.y.resize(K, 7);
  const Quat q0 = QuatExp(Eigen::Vector3d(0.4, -1.1, 2.5));
  const Eigen::Vector3d axis = Eigen::Vector3d(0.0, 0.6, 0.8);
  for (int k = 0; k < K; ++k) {
    const double u = d.t(k) / T;
    d.y(k, 0) = pp.y(k, 0);
    d.y(k, 1) = pp.y(k, 1);
    d.y(k, 2) = 0.25 - 0.05 * MinJerk(u) + noise_m * noise();
    const Eigen::Vector3d n(noise(), noise(), noise());
    const double a = 40.0 * M_PI / 180.0 * std::pow(std::sin(M_PI * MinJerk(u)), 2);
    const Quat q = QuatMultiply(QuatMultiply(q0, QuatExp(a * axis)), QuatExp(noise_rad * n));
    d.y.row(k).tail<4>() = (k % 10 == 5 ? -q : q).transpose();
  }
  d.dof_names = {"x", "y", "z", "qw", "qx", "qy", "qz"};
  d.source = "synthetic pose return";
  return d;
}

void WriteSynthData(const std::string& dir, std::uint64_t seed) {
  const Demonstration ins = SynthInsertion(seed);
  std::ostringstream a;
  a << "# SYNTHETIC data made by `revdmp synth` (seed " << seed << "): approach-and-insert at 125 Hz, no time column\n";
  a << "x,y,z\n";
  for (int k = 0; k < ins.samples(); ++k) a << Fmt(ins.y(k, 0)) << "," << Fmt(ins.y(k, 1)) << "," << Fmt(ins.y(k, 2)) << "\n";
  WriteFileAtomically(dir + "/insertion_125hz.csv", a.str());

  const Demonstration pp = SynthPickPlace(seed);
  std::ostringstream b;
  b << "# SYNTHETIC data made by `revdmp synth` (seed " << seed << "): pick-and-place arc, jittered time stamps\n";
  b << "t,x,y\n";
  for (int k = 0; k < pp.samples(); ++k) b << Fmt(pp.t(k)) << "," << Fmt(pp.y(k, 0)) << "," << Fmt(pp.y(k, 1)) << "\n";
  WriteFileAtomically(dir + "/pick_place.csv", b.str());

  // The poses, with their time stamps and every column as generated (the
  // rotation vector's flip at pi and the quaternion's sign changes included).
  const auto write_pose = [&](const Demonstration& d, const std::string& file, const std::string& what) {
    std::ostringstream c;
    c << "# SYNTHETIC data made by `revdmp synth` (seed " << seed << "): " << what << "\n";
    c << "t";
    for (const std::string& n : d.dof_names) c << "," << n;
    c << "\n";
    for (int k = 0; k < d.samples(); ++k) {
      c << Fmt(d.t(k));
      for (int j = 0; j < d.dofs(); ++j) c << "," << Fmt(d.y(k, j));
      c << "\n";
    }
    WriteFileAtomically(dir + "/" + file, c.str());
  };
  write_pose(SynthPoseCrossingPi(seed), "pose_crossing_pi.csv",
             "tool pose, UR-style rotation vector that flips at pi during the motion");
  write_pose(SynthPoseReturn(seed), "pose_return.csv",
             "tool pose, quaternion turning 40 deg and back, every 10th sample logged with the opposite sign");
}

}  // namespace revdmp
