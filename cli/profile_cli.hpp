// `revdmp profile`: the fastest speed profile of a reversible DMP under
// per-DOF velocity and acceleration limits (speed_profile.hpp,
// docs/profile.md), written as a file that `revdmp rollout --speed-profile`
// executes, with a summary against the constant lambda of `revdmp tune`.
// Infeasible limits: the phase where they fail, exit status 5, no output.
#pragma once

#include <CLI/CLI.hpp>

#include "experiment_cli.hpp"

namespace revdmp {

void AddProfileCommand(CLI::App& app, SubcommandHooks* hooks);

}  // namespace revdmp
