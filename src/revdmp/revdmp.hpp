// revdmp: reversible Dynamic Movement Primitives. The umbrella header: the
// whole public API of find_package(revdmp)'s revdmp::revdmp in one include.
// A program that needs only a part may include that part's headers (and link
// its target, e.g. revdmp::core) instead.
#pragma once

// Models, learning, execution (revdmp::core).
#include "revdmp/amplitude.hpp"
#include "revdmp/basis.hpp"
#include "revdmp/demonstration.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/error.hpp"
#include "revdmp/fixed_step.hpp"
#include "revdmp/integrator.hpp"
#include "revdmp/learning.hpp"
#include "revdmp/movement_system.hpp"
#include "revdmp/ode_system.hpp"
#include "revdmp/primitive.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/options.hpp"
#include "revdmp/sd_dmp.hpp"
#include "revdmp/speed_profile.hpp"

// Demonstration and model files (revdmp::io).
#include "revdmp/io/demo_io.hpp"
#include "revdmp/io/mat_check.hpp"

// Solver adapters: CVODE, Ceres fits, gain tuning with Ipopt or NLopt
// (revdmp::cvode, revdmp::ceres, revdmp::ipopt, revdmp::nlopt).
#include "revdmp/models/builtin.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/solvers/ceres_fit.hpp"
#include "revdmp/solvers/cvode_integrator.hpp"
#include "revdmp/solvers/gain_problem.hpp"
#include "revdmp/solvers/ipopt_gain_solver.hpp"
#include "revdmp/solvers/ipopt_profile.hpp"
#include "revdmp/solvers/nlopt_gain_solver.hpp"

// Workflows: preparation, rollouts, metrics, synthetic data (revdmp::workflow).
#include "revdmp/workflow/memory_policy.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/workflow/synth.hpp"
#include "revdmp/workflow/tuning.hpp"

// Experiments: drivers, configurations, sweeps, simulations (revdmp::experiments).
#include "revdmp/experiments/contact_sim.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/experiment_config.hpp"
#include "revdmp/experiments/showcase.hpp"
#include "revdmp/experiments/slurm.hpp"
#include "revdmp/experiments/strategies.hpp"
#include "revdmp/experiments/sweep.hpp"
