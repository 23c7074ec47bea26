// The project's own synthetic demonstrations (data/), made by a documented,
// seeded generator. Clearly synthetic: no licence restrictions.
#pragma once

#include <cstdint>
#include <string>

#include "revdmp/demonstration.hpp"

namespace revdmp {

/// Approach-and-insert motion of a tool tip, 3 DOFs [m], 4 s at 125 Hz
/// (501 samples), as a robot log without time stamps:
///   x: approach 0.40 -> 0.55 (minimum-jerk)
///   y: a lateral detour 0.10 -> 0.14 -> 0.10 that ends where it started (g = y0)
///   z: descent 0.30 -> 0.12 (g < y0), the last 20 % a slow insertion of 2 cm
/// plus white sensor noise (sigma = noise_m) from a seeded generator.
Demonstration SynthInsertion(std::uint64_t seed, double noise_m = 2e-4);

/// A 2-DOF pick-and-place arc with jittered (non-uniform) time stamps,
/// about 100 Hz for 3 s: y rises and falls back 5 mm above where it started.
Demonstration SynthPickPlace(std::uint64_t seed, double noise_m = 1e-4);

/// A 6-DOF tool pose logged as a UR controller does (columns t,x,y,z,rx,ry,rz),
/// 4 s at 125 Hz: the insertion motion's positions and an orientation whose
/// angle about a fixed axis goes 2.95 -> 3.35 rad (minimum-jerk) with a
/// 0.3 rad side swing, so it crosses pi and the logged (shortest) rotation
/// vector flips to the other side of the ball; noise sigma = noise_m on the
/// positions and noise_rad on the rotation (applied before taking the log).
Demonstration SynthPoseCrossingPi(std::uint64_t seed, double noise_m = 2e-4, double noise_rad = 1e-3);

/// A pose with quaternion columns (t,x,y,z,qw,qx,qy,qz), 3 s at 100 Hz: the
/// pick-and-place positions plus a z, and an orientation that turns by 40 deg
/// and back, ending where it started; every 10th sample's quaternion is
/// logged with the opposite sign (as some loggers do).
Demonstration SynthPoseReturn(std::uint64_t seed, double noise_m = 1e-4, double noise_rad = 5e-4);

/// Writes the synthetic data set into `dir`: insertion_125hz.csv (no `t`
/// column: learn it with --rate 125), pick_place.csv (with `t`), and the
/// poses pose_crossing_pi.csv (SynthPoseCrossingPi) and pose_return.csv
/// (SynthPoseReturn), each with its `t` column.
void WriteSynthData(const std::string& dir, std::uint64_t seed);

}  // namespace revdmp
