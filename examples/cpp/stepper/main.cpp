// Learns a reversible DMP from a demonstration and drives it with the
// real-time RK4 stepper at 125 Hz: forward, halt, back to the start, then
// forward again to a new goal.   usage: stepper DEMO.csv
#include <exception>
#include <iostream>

#include <revdmp/revdmp.hpp>

using revdmp::VectorXd;

int main(int argc, char** argv) try {
  if (argc != 2) {
    std::cerr << "usage: " << argv[0] << " DEMO.csv\n";
    return 2;
  }
  const revdmp::Demonstration demo = revdmp::LoadCsv(argv[1]);
  const revdmp::RdmpModel model = revdmp::LearnRdmp(demo, {});
  revdmp::RdmpSystem system(model);  // refers to the model, which outlives it

  const double dt = 0.008;  // one control period [s]
  const int steps = static_cast<int>(model.duration / dt);  // the demonstrated duration
  revdmp::FixedStepIntegrator rk4(revdmp::FixedStepMethod::kRk4, dt);
  VectorXd x(system.state_size());
  system.InitialState(x);
  rk4.Reset(system, 0.0, x);
  auto run = [&](double speed, int steps) {  // speed: 1 forward, 0 halted, -1 backward
    system.SetSpeed(speed);
    for (int k = 0; k < steps; ++k)
      if (!rk4.Step(dt)) throw revdmp::NumericalError("the state is no longer finite");
    VectorXd y(system.dofs());
    system.PositionsOf(rk4.state(), y);
    return y;
  };

  const VectorXd start = system.start();
  const VectorXd middle = run(1.0, steps / 2);  // halfway along the demonstration
  const VectorXd halted = run(0.0, 50);         // 0.4 s at speed 0
  const VectorXd back = run(-1.0, steps / 2);  // the same time backwards
  VectorXd goal = system.goal();
  goal(0) += 0.05;                      // the goal moves 5 cm along the first DOF
  system.SetGoal(goal);
  const VectorXd end = run(1.0, steps + 25);  // to the end and 0.2 s on

  const double moved = (halted - middle).norm(), returned = (back - start).norm();
  const double missed = (end - goal).norm();
  std::cout << "halfway at " << middle.transpose() << ", moved " << moved << " while halted\n"
            << "back to " << returned << " of the start, new goal missed by " << missed << "\n";

  // Every term of the reversible DMP is proportional to the speed, so a halt
  // holds the state exactly. Backwards the model retraces the demonstration,
  // forwards it ends at the goal, both to about 0.2 % of the movement's span
  // here (end-point accuracy of the learned model); the check allows 0.5 %.
  const double span = (demo.y.colwise().maxCoeff() - demo.y.colwise().minCoeff()).maxCoeff();
  const double tolerance = 0.005 * span;
  const bool ok = moved == 0.0 && returned < tolerance && missed < tolerance;
  std::cout << (ok ? "ok" : "FAILED") << "\n";
  return ok ? 0 : 1;
} catch (const std::exception& e) {
  std::cerr << "error: " << e.what() << "\n";
  return 1;
}
