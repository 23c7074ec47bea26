// Hook through which the experiment and sweep subcommands join the CLI.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <utility>
#include <vector>

namespace revdmp {

/// Subcommands registered by a module, each with the action to run when it
/// was parsed (returning the exit code).
struct SubcommandHooks {
  std::vector<std::pair<CLI::App*, std::function<int()>>> commands;
};

/// Adds `experiment` and `sweep` (and what belongs to them) to `app`.
void AddExperimentCommands(CLI::App& app, SubcommandHooks* hooks);

}  // namespace revdmp
