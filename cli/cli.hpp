// The `revdmp` command line: subcommands learn, rollout, evaluate, synth, demo.
#pragma once

namespace revdmp {

/// Runs the CLI; returns the process exit code. Errors are printed to stderr
/// as "revdmp: error: ..." and give a non-zero code; no output file is left.
int RunCli(int argc, char** argv);

}  // namespace revdmp
