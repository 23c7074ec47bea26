// `revdmp tune`: the flags of the gain tuning (src/revdmp/workflow/tuning.hpp).
#pragma once

#include <CLI/CLI.hpp>

#include "experiment_cli.hpp"

namespace revdmp {

void AddTuneCommand(CLI::App& app, SubcommandHooks* hooks);

}  // namespace revdmp
