// Experiment and sweep subcommands (src/app/experiment_cli.hpp).
// No experiment driver is registered yet.
#include "app/experiment_cli.hpp"

namespace revdmp {

void AddExperimentCommands(CLI::App& /*app*/, SubcommandHooks* /*hooks*/) {}

}  // namespace revdmp
