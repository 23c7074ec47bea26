// revdmp: reversible Dynamic Movement Primitives — command-line entry point.
#include "app/cli.hpp"

int main(int argc, char** argv) { return revdmp::RunCli(argc, argv); }
