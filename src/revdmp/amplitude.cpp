// Per-DOF amplitude and spatial generalisation. See amplitude.hpp.
#include "revdmp/amplitude.hpp"

#include <cmath>

#include "revdmp/error.hpp"

namespace revdmp {

std::string ToString(AmplitudeMode mode) {
  switch (mode) {
    case AmplitudeMode::kRange: return "range";
    case AmplitudeMode::kDisplacement: return "displacement";
  }
  return "unknown";
}

bool FromString(const std::string& s, AmplitudeMode* mode) {
  if (s == "range") { *mode = AmplitudeMode::kRange; return true; }
  if (s == "displacement") { *mode = AmplitudeMode::kDisplacement; return true; }
  return false;
}

DofAmplitude MakeDofAmplitude(double y0, double g, double range, const AmplitudeOptions& options,
                              const std::string& dof_name) {
  DofAmplitude a;
  a.y0 = y0;
  a.g = g;
  const double D = g - y0;
  // A constant DOF (range 0) gets range 1 in its own units: its forcing
  // target is zero, so any positive scale is exact.
  const double tiny = 1e-12 * (1.0 + std::abs(y0) + std::abs(g));
  a.range = range > tiny ? range : 1.0;
  const double sign = D < 0.0 ? -1.0 : 1.0;
  if (options.mode == AmplitudeMode::kDisplacement) {
    if (!(std::abs(D) > 1e-9 * a.range) || !(std::abs(D) > tiny)) {
      throw InputError("DOF '" + dof_name + "' ends where it starts (g - y0 = " +
                       std::to_string(D) +
                       "): amplitude mode 'displacement' (the printed (g - y0) scale) cannot "
                       "represent it; use amplitude mode 'range'");
    }
    a.amplitude = D;
    a.scaled = true;
  } else {
    a.amplitude = sign * std::max(std::abs(D), a.range);
    a.scaled = std::abs(D) >= options.degenerate_threshold * a.range;
  }
  return a;
}

DofMap MakeDofMap(const DofAmplitude& a, double y0, double g, double min_scale) {
  DofMap m;
  m.y0 = y0;
  m.g = g;
  const double D = a.g - a.y0;
  const double disp = g - y0;
  if (a.scaled) {
    double S = disp / D;
    if (std::abs(S) < min_scale) S = (S < 0.0 ? -min_scale : min_scale);
    m.S = S;
  } else {
    m.S = 1.0;
  }
  m.delta = disp - m.S * D;
  return m;
}

}  // namespace revdmp
