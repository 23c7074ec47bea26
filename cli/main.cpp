// revdmp: reversible Dynamic Movement Primitives — command-line entry point.
#include "cli.hpp"
#include "revdmp/workflow/memory_policy.hpp"

int main(int argc, char** argv) {
  revdmp::RetainFreedMemory();  // sweeps learn one demonstration after another (memory_policy.hpp)
  return revdmp::RunCli(argc, argv);
}
