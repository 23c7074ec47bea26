// Experiments and sweeps from Python: `revdmp experiment` / `revdmp sweep`
// (experiments/revdmp/experiments/experiment.hpp, sweep.hpp), GIL released.
#include <thread>

#include "bindings.hpp"
#include "revdmp/error.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/experiment_config.hpp"
#include "revdmp/experiments/sweep.hpp"

namespace revdmp::python {

namespace {

int Jobs(py::object jobs) {
  if (jobs.is_none()) {
    const unsigned n = std::thread::hardware_concurrency();
    return n > 0 ? static_cast<int>(n) : 1;
  }
  const long long j = jobs.cast<long long>();
  if (j < 1) throw InputError("jobs = " + std::to_string(j) + " must be >= 1");
  return static_cast<int>(j);
}

std::vector<std::string> Paths(py::object data) {
  std::vector<std::string> out;
  if (data.is_none()) return out;
  if (py::isinstance<py::str>(data)) return {data.cast<std::string>()};
  for (py::handle d : data) out.push_back(py::cast<std::string>(py::str(d)));
  return out;
}

}  // namespace

void BindExperiments(py::module_& m) {
  m.def("_run_experiment", [](const std::string& config, const std::string& out, py::object jobs, py::object data) {
          const int j = Jobs(jobs);
          const auto paths = Paths(data);
          const std::string dir = out.empty() ? "results/" + LoadExperimentConfig(config).params.Str("experiment.name") : out;
          py::gil_scoped_release release;
          RunExperimentCommand(config, dir, j, paths, "python: revdmp.run_experiment(" + config + ")");
          return dir;
        }, py::arg("config"), py::arg("out") = "", py::arg("jobs") = py::none(), py::arg("data") = py::none());
  m.def("_run_sweep", [](const std::string& config, const std::string& out, py::object jobs, bool resume,
                         const std::string& shard, py::object data) {
          SweepOptions o;
          o.config = config;
          o.out = out.empty() ? "results/" + LoadExperimentConfig(config).params.Str("experiment.name") + "-sweep" : out;
          o.jobs = Jobs(jobs);
          o.resume = resume;
          ParseShard(shard, &o.shard_index, &o.shard_count);
          o.data_override = Paths(data);
          o.command_line = "python: revdmp.run_sweep(" + config + ")";
          py::gil_scoped_release release;
          RunSweepCommand(o);
          return o.out;
        }, py::arg("config"), py::arg("out") = "", py::arg("jobs") = py::none(), py::arg("resume") = false,
        py::arg("shard") = "0/1", py::arg("data") = py::none());
  m.def("_merge_sweeps", [](const std::vector<std::string>& dirs, const std::string& out) {
          py::gil_scoped_release release;
          MergeSweepCommand(dirs, out);
          return out;
        }, py::arg("dirs"), py::arg("out"));
}

}  // namespace revdmp::python
