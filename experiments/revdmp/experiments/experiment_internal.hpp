// Pieces shared by the experiment drivers (experiment*.cpp, contact_sim.cpp):
// data loading, the compared models, simulation with events, parallel loops.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/strategies.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/sd_dmp.hpp"

namespace revdmp {


/// Loads data.paths (see the schema) in order: files sorted by name, every
/// demonstration of each file up to data.max_demos_per_file. Skipped entries
/// (unset ${VAR}) are reported in `notes`. Throws InputError if nothing is
/// loaded or a file cannot be read. Demonstrations with orientation columns
/// (qw,qx,qy,qz or rx,ry,rz) are kept only if `poses`, the others only if not:
/// each skipped one gets a note.
std::vector<DemoItem> LoadExperimentData(const ParamSet& p, const std::string& config_dir, std::vector<std::string>* notes,
                                         bool poses = false);

/// A compared strategy (strategies.hpp), by value; equal if the names are.
class ModelId {
 public:
  explicit ModelId(Strategy s) : s_(std::make_shared<const Strategy>(std::move(s))) {}
  const Strategy& operator*() const { return *s_; }
  const Strategy* operator->() const { return s_.get(); }
  bool operator==(const ModelId& o) const { return s_->name == o.s_->name; }
  bool operator!=(const ModelId& o) const { return !(*this == o); }
  bool operator<(const ModelId& o) const { return s_->name < o.s_->name; }

 private:
  std::shared_ptr<const Strategy> s_;
};
inline std::string ToString(const ModelId& m) { return m->name; }
std::vector<ModelId> SelectedModels(const ParamSet& p);
/// A reversible model run backwards by its speed (rdmp_*, sd, reversible plugins).
bool IsReversibleModel(ModelId m);

/// The learning request of strategy `s` from the config: the options of its
/// model's section with the strategy's overrides, and the section's fit
/// method. Throws InputError naming the key of a value outside its bounds.
LearnRequest ModelOptionsFrom(const ParamSet& p, const Strategy& s);
/// Integrator settings of [rollout] (output times are set by each driver).
RolloutOptions RolloutOptionsFrom(const ParamSet& p);

/// The learned models of one demonstration (only those the selection needs;
/// strategies with the same model and options share one).
class ModelSet {
 public:
  static ModelSet Learn(const Demonstration& demo, const ParamSet& p, const std::vector<ModelId>& models);
  /// The system that executes m forwards. Throws NumericalError with the
  /// learning failure if m was not learned.
  std::unique_ptr<MovementSystem> Forward(ModelId m) const;
  /// A pair's second primitive (learned on the time-reversed demonstration).
  std::unique_ptr<MovementSystem> BackwardPrimitive(ModelId m) const;
  /// The learned forward model, or nullptr if learning failed.
  const Primitive* Model(ModelId m) const;
  /// Empty if m was learned, else the reason.
  std::string Error(ModelId m) const;

 private:
  std::map<std::string, std::string> key_;  // strategy name -> learning key
  std::map<std::string, Primitive> learned_, reversed_;
  std::map<std::string, std::string> errors_;
};

/// A change of the inputs at time t: a new speed and/or a push (added to
/// the positions, x.segment(1, D): the layout of every model here).
struct PlanEvent {
  double t = 0.0;
  std::optional<double> lambda;
  Eigen::VectorXd push;  // size D, or empty
};

struct PlanResult {
  Eigen::VectorXd t;
  Eigen::MatrixXd y;      // rows after a failure are NaN
  Eigen::MatrixXd state;  // idem
  Eigen::Index valid = 0;  // rows filled
  std::string failure;     // empty if the whole plan ran
  bool ok() const { return failure.empty(); }
};

/// Integrates `sys` from state x0 at t = 0 with speed lambda0, applying the
/// events in time order (a push restarts the integrator at the pushed
/// state; a speed change notifies a discontinuity), writing outputs at
/// `times` (increasing, >= 0). A numerical failure ends the plan: it is
/// returned in `failure`, never thrown.
PlanResult RunPlan(MovementSystem& sys, const Eigen::VectorXd& x0, double lambda0, std::vector<PlanEvent> events,
                   const Eigen::VectorXd& times, const RolloutOptions& integ);

/// Forward for n_fwd output steps of dt, then back for n_back steps:
/// reversible models and dmp_naive by lambda = -1 on the same system,
/// dmp_pair by its backward primitive started at the reached position with
/// the demonstrated start as goal. Optional pushes at a time relative to the
/// start of each part. The result holds n_fwd + n_back + 1 rows.
PlanResult RunForwardThenBack(const ModelSet& set, ModelId m, const Demonstration& demo, int n_fwd, int n_back,
                              double dt, const RolloutOptions& integ, const std::optional<PlanEvent>& fwd_push = {},
                              const std::optional<PlanEvent>& back_push = {});

/// Runs fn(i) for i in [0, n) on up to `jobs` threads. Exceptions are
/// rethrown (the one of the smallest i) after all threads joined.
void ParallelFor(int n, int jobs, const std::function<void(int)>& fn);

/// Per-DOF range of the demonstration (as DofRanges).
Eigen::VectorXd Ranges(const Demonstration& demo);

/// Summary statistics of the finite values of v (NaN for none), inf values
/// count as +inf in max and in the quantiles.
struct Stats {
  int n = 0, nonfinite = 0;
  double median = NAN, mean = NAN, p90 = NAN, max = NAN;
};
Stats Summarise(std::vector<double> v);

/// Appends "<prefix>_median, _p90, _max" headers / cells.
void AddStatsHeader(std::vector<std::string>* header, const std::string& prefix);
void AddStatsCells(std::vector<std::string>* row, const Stats& s);

/// Drivers (experiment_drivers.cpp, contact_sim.cpp).
ExperimentOutput RunAccuracy(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);
ExperimentOutput RunGeneralisation(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);
ExperimentOutput RunReversibility(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);
ExperimentOutput RunPerturbation(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);
ExperimentOutput RunSpeed(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);
ExperimentOutput RunRecovery(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);
ExperimentOutput RunFigures(const ParamSet& p);
ExperimentOutput RunProfiles(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);  // profile_experiment.cpp
ExperimentOutput RunOrientation(const ParamSet& p, const std::vector<DemoItem>& data, int jobs);  // orientation_experiment.cpp

}  // namespace revdmp
