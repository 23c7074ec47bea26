// The `revdmp` command line. Each subcommand only wires library calls:
// loading, learning, rolling out and writing are in src/ and solvers/.
#include "cli.hpp"

#include <sys/statvfs.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <iterator>
#include <list>
#include <sstream>

#include "experiment_cli.hpp"
#include "fit_flags.hpp"
#include "fit_report.hpp"
#include "parse.hpp"
#include "revdmp/workflow/metrics.hpp"
#include "revdmp/workflow/prepare.hpp"
#include "revdmp/speed_profile.hpp"
#include "revdmp/workflow/rollout.hpp"
#include "revdmp/experiments/showcase.hpp"
#include "revdmp/workflow/synth.hpp"
#include "tune_cli.hpp"
#include "profile_cli.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/model_json.hpp"
#include "revdmp/experiments/experiment.hpp"
#include "revdmp/experiments/strategies.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/error.hpp"

namespace revdmp {

namespace {

template <typename E>
E ParseEnum(const std::string& flag, const std::string& value, std::initializer_list<E> all) {
  E e{};
  if (FromString(value, &e)) return e;
  std::string valid;
  for (E v : all) valid += (valid.empty() ? "" : ", ") + ToString(v);
  throw InputError(flag + ": unknown value '" + value + "' (valid: " + valid + ")");
}

/// Free space an output directory must have before work starts.
constexpr double kMinFreeBytes = 1 << 20;

/// Refuses an output path whose directory does not exist or is not writable,
/// before any work is done.
void CheckOutputPath(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  if (access(dir.c_str(), F_OK) != 0) throw InputError("output directory '" + dir + "' does not exist");
  if (access(dir.c_str(), W_OK) != 0) throw InputError("output directory '" + dir + "' is not writable");
  struct statvfs fs {};
  if (statvfs(dir.c_str(), &fs) == 0) {
    if (fs.f_flag & ST_RDONLY) throw InputError("output directory '" + dir + "' is on a read-only file system");
    const double free_bytes = static_cast<double>(fs.f_bavail) * static_cast<double>(fs.f_frsize);
    if (free_bytes < kMinFreeBytes)
      throw InputError("output directory '" + dir + "' is full (" + std::to_string(static_cast<long>(free_bytes)) +
                       " bytes free; at least 1 MiB needed)");
  }
}

// ---- shared option groups ----

struct DemoFlags {
  int index = 0;
  double rate = 0.0;
  std::string glitches = "error";
  double glitch_ratio = 20.0;
  void Add(CLI::App* app) {
    app->add_option("--index", index, "Demonstration index inside a MAT-file (0-based)")->check(CLI::NonNegativeNumber);
    app->add_option("--rate", rate, "Sampling rate [Hz] for files without time stamps")->check(CLI::PositiveNumber);
    app->add_option("--glitches", glitches,
                    "Single-sample glitches: error (refuse, listing them), repair (interpolate), exclude "
                    "(drop samples), ignore")->capture_default_str();
    app->add_option("--glitch-ratio", glitch_ratio, "A glitch departs from its neighbours by more than this many "
                    "typical steps")->capture_default_str()->check(CLI::PositiveNumber);
  }
  PrepareOptions Options() const {
    PrepareOptions p;
    p.load.index = index;
    p.load.rate_hz = rate;
    p.glitches = ParseEnum("--glitches", glitches, {GlitchPolicy::kError, GlitchPolicy::kRepair, GlitchPolicy::kExclude, GlitchPolicy::kIgnore});
    p.glitch_detection.ratio_threshold = glitch_ratio;
    return p;
  }
};

struct IntegratorFlags {
  std::string integrator = "cvode";
  std::string method = "bdf";
  double rtol = 1e-8, atol = 1e-10, max_step = 0.0, step = 0.0;
  long max_steps = 100000;
  void Add(CLI::App* app) {
    app->add_option("--integrator", integrator, "cvode, rk4 or euler")->capture_default_str();
    app->add_option("--method", method, "CVODE method: bdf (analytic Jacobian) or adams")->capture_default_str();
    app->add_option("--rtol", rtol, "CVODE relative tolerance")->capture_default_str();
    app->add_option("--atol", atol, "CVODE absolute tolerance (times each state's scale)")->capture_default_str();
    app->add_option("--max-step", max_step, "CVODE largest step [s] (0 = unlimited)")->capture_default_str();
    app->add_option("--max-steps", max_steps, "CVODE step budget between two outputs")->capture_default_str();
    app->add_option("--step", step, "rk4/euler step [s] (default: --dt)");
  }
  void Apply(RolloutOptions* o) const {
    o->integrator = ParseEnum("--integrator", integrator, {IntegratorKind::kCvode, IntegratorKind::kRk4, IntegratorKind::kEuler});
    CvodeOptions::Method m;
    if (!CvodeOptions::FromString(method, &m)) throw InputError("--method: unknown value '" + method + "' (valid: bdf, adams)");
    o->cvode.method = m;
    o->cvode.rtol = rtol;
    o->cvode.atol = atol;
    o->cvode.max_step = max_step;
    o->cvode.max_num_steps = max_steps;
    std::string err;
    if (!o->cvode.IsValid(&err)) throw InputError("integrator options: " + err);
    if (step < 0.0 || !std::isfinite(step)) throw InputError("--step must be > 0");
    o->step = step;
  }
};

/// --model and every registered model's options, as flags generated from the
/// model descriptors (models/registry.hpp). A flag given for an option the
/// chosen model does not have is refused, naming the model's options.
class ModelFlags {
 public:
  void Add(CLI::App* app) {
    std::string models;
    for (const ModelDescriptor* d : RegisteredModels()) models += "\n  " + d->name + ": " + d->description;
    app->add_option("--model", model_, "Model (default rdmp):" + models);
    // One flag per option name, shared by the models that have it.
    for (const ModelDescriptor* d : RegisteredModels()) {
      for (const OptionSpec& o : d->options) {
        auto it = std::find_if(flags_.begin(), flags_.end(), [&](const Flag& f) { return f.name == o.name; });
        if (it == flags_.end()) {
          flags_.push_back(Flag{o.name, o.Flag(), {}, nullptr, {}, {}, {}});
          it = std::prev(flags_.end());
        }
        const std::string text = o.help + " (default " + FormatOptionValue(o.default_value) + ", " + o.BoundsText() + ")";
        auto same = std::find_if(it->helps.begin(), it->helps.end(), [&](const auto& h) { return h.second == text; });
        if (same != it->helps.end()) same->first += ", " + d->name;
        else it->helps.emplace_back(d->name, text);
      }
    }
    for (Flag& f : flags_) {
      for (const auto& [models, text] : f.helps) f.help += (f.help.empty() ? "" : "; ") + models + ": " + text;
      std::string names = f.flag;
      const OptionSpec* spec = AnySpec(f.name);
      for (const auto& alias : spec->cli_aliases) names += "," + alias;
      f.option = app->add_option(names, f.text, f.help);
      for (const auto& [sw, value] : spec->cli_switches) {
        CLI::Option* opt = app->add_flag(std::string(sw))->description("Sets " + f.name + " = " + (value ? "true" : "false"));
        f.switches.push_back(Switch{opt, value, sw});
      }
    }
  }

  /// The chosen model's options from the flags given; an InputError names
  /// the flag.
  OptionValues Values(const ModelDescriptor& d) const {
    OptionValues v;
    for (const Flag& f : flags_) {
      const bool given = f.option->count() > 0;
      const Switch* sw = nullptr;
      for (const Switch& s : f.switches)
        if (s.option->count() > 0) sw = &s;
      if (!given && !sw) continue;
      const std::string used = given ? f.flag : sw->flag;
      const OptionSpec* spec = d.FindOption(f.name);
      if (!spec) {
        std::string valid;
        for (const auto& o : d.options) valid += (valid.empty() ? "" : ", ") + o.Flag();
        throw InputError(used + " is not an option of model '" + d.name + "' (its options: " + valid + ")");
      }
      if (given && sw) throw InputError(f.flag + " and " + sw->flag + " exclude each other");
      OptionValue value;
      try {
        value = given ? spec->Parse(f.text) : OptionValue(sw->value);
      } catch (const InputError& e) {
        throw InputError(used + ": " + e.what());
      }
      const std::string err = spec->Check(value);
      if (!err.empty()) throw InputError(used + ": model '" + d.name + "': " + err);
      v.Set(f.name, value);
    }
    return v;
  }

  /// Learns from r->demos (one, or several with --demos) with the method and
  /// options of `fit`; `summary` receives Ceres' summary.
  Primitive Learn(const FitFlags& fit, LearnRequest* r, CeresFitSummary* summary) const {
    const ModelDescriptor* d = nullptr;
    try {
      d = &FindModel(model_);
    } catch (const InputError& e) {
      throw InputError(std::string("--model: ") + e.what());
    }
    if (r->demos.size() > 1 && !d->multi_demo)
      throw InputError("--demos: model '" + d->name + "' learns from one demonstration (several: --model rdmp)");
    r->options = Values(*d);
    r->fit.method = fit.Method();
    r->fit.start = fit.StartRegression();
    r->fit.ceres = fit.Options();
    return revdmp::Learn(d->name, *r, summary);
  }

 private:
  struct Switch {
    CLI::Option* option;
    bool value;
    std::string flag;
  };
  struct Flag {
    std::string name, flag, text;
    CLI::Option* option;
    std::vector<Switch> switches;
    std::string help;
    std::vector<std::pair<std::string, std::string>> helps;  // (models, text): models sharing a text are listed together
  };
  static const OptionSpec* AnySpec(const std::string& name) {
    for (const ModelDescriptor* d : RegisteredModels())
      if (const OptionSpec* s = d->FindOption(name)) return s;
    return nullptr;
  }
  std::string model_ = "rdmp";
  std::list<Flag> flags_;  // stable addresses: CLI11 keeps pointers to `text`
};

/// --demos: "all" or 0-based indices "i,j,..." (distinct, each < count).
std::vector<int> ParseDemoIndices(const std::string& text, int count) {
  std::vector<int> out;
  if (text == "all") {
    for (int i = 0; i < count; ++i) out.push_back(i);
    return out;
  }
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || end != item.c_str() + item.size() || v < 0)
      throw InputError("--demos: '" + item + "' is not a non-negative integer (give 'all' or indices i,j,...)");
    if (v >= count)
      throw InputError("--demos: index " + item + " is out of range: the file has " + std::to_string(count) +
                       " demonstration(s), indices 0.." + std::to_string(count - 1));
    if (std::find(out.begin(), out.end(), static_cast<int>(v)) != out.end())
      throw InputError("--demos: index " + item + " is given twice");
    out.push_back(static_cast<int>(v));
  }
  if (out.empty()) throw InputError("--demos: no index given");
  return out;
}

void PrintErrors(const std::vector<DofErrors>& errs) {
  std::printf("  %-12s %12s %10s %10s %10s\n", "DOF", "range", "RMSE %", "max %", "end %");
  for (const auto& e : errs)
    std::printf("  %-12s %12.6g %10.4f %10.4f %10.4f\n", e.name.c_str(), e.range, e.rmse_pct(), e.max_pct(), e.end_pct());
}

}  // namespace

int RunCli(int argc, char** argv) {
  CLI::App app{"revdmp: reversible Dynamic Movement Primitives (Iturrate et al. 2019) and the classic DMP"};
  app.require_subcommand(1);

  // learn
  CLI::App* learn = app.add_subcommand("learn", "Learn a model from one demonstration (CSV or MAT-file)");
  std::string learn_demo, learn_out;
  DemoFlags learn_demo_flags;
  ModelFlags model_flags;
  IntegratorFlags learn_integ;
  learn->add_option("demo", learn_demo, "Demonstration file (.csv or .mat)")->required();
  learn->add_option("-o,--output", learn_out, "Model file to write (JSON)")->required();
  std::string learn_demos;
  FitFlags fit_flags;
  learn_demo_flags.Add(learn);
  CLI::Option* learn_demos_opt =
      learn->add_option("--demos", learn_demos,
                        "Several demonstrations of one skill in a MAT-file, fitted by one model (rdmp; ls or a Ceres "
                        "method): 'all' or 0-based indices i,j,...");
  model_flags.Add(learn);
  fit_flags.Add(learn);

  // rollout
  CLI::App* rollout = app.add_subcommand("rollout", "Execute a model and write the trajectory as CSV");
  std::string ro_model, ro_out, ro_goal, ro_start, ro_schedule = "0:1";
  double ro_dt = 0.001, ro_duration = 0.0;
  IntegratorFlags ro_integ;
  rollout->add_option("model", ro_model, "Model file (JSON)")->required();
  rollout->add_option("-o,--output", ro_out, "Trajectory CSV to write (t, then the DOFs)")->required();
  rollout->add_option("--dt", ro_dt, "Output spacing [s] (and rk4/euler step)")->capture_default_str();
  rollout->add_option("--duration", ro_duration, "Length [s] (default: until the phase ends after the last speed switch)");
  rollout->add_option("--goal", ro_goal, "New goal, one value per DOF: v1,v2,...");
  rollout->add_option("--start", ro_start, "New start, one value per DOF: v1,v2,...");
  rollout->add_option("--lambda-schedule", ro_schedule,
                      "Speed t0:l0,t1:l1,...: piecewise constant from each time on (0:1,3:-1 = forward 3 s, then back), or piecewise "
                      "linear with a linear: prefix (linear:0:1,1:0,2:-1 slows, halts and reverses smoothly)")
      ->capture_default_str();
  ro_integ.Add(rollout);
  std::string ro_profile;
  rollout->add_option("--speed-profile", ro_profile, "Execute a speed profile written by revdmp profile (sets the speed, start state, start, goal, duration)");

  // evaluate
  CLI::App* evaluate = app.add_subcommand("evaluate", "Reproduction errors of a model against a demonstration");
  std::string ev_model, ev_demo;
  DemoFlags ev_demo_flags;
  IntegratorFlags ev_integ;
  evaluate->add_option("model", ev_model, "Model file (JSON)")->required();
  evaluate->add_option("demo", ev_demo, "Demonstration file")->required();
  std::string ev_lambda = "1";
  ev_demo_flags.Add(evaluate);
  ev_integ.Add(evaluate);
  evaluate->add_option("--lambda", ev_lambda,
                       "Speed of the reproduction: a number > 0, or auto = model duration / demonstration duration "
                       "(a model of several demonstrations reproduces each at its own duration)")
      ->capture_default_str();

  // synth
  CLI::App* synth = app.add_subcommand("synth", "Write the project's synthetic demonstrations into a directory");
  std::string synth_dir;
  std::uint64_t synth_seed = 1;
  synth->add_option("dir", synth_dir, "Output directory")->required();
  synth->add_option("--seed", synth_seed, "Random seed")->capture_default_str();

  // demo (the main job for now)
  CLI::App* showcase = app.add_subcommand("demo", "Learn, reproduce, reverse and generalise on demonstration files, printing the errors");
  ShowcaseOptions sc;
  showcase->add_option("paths", sc.paths, "Demonstration files or directories (.csv, .mat)")->required();
  showcase->add_option("--rate", sc.csv_rate, "Rate [Hz] for CSV files without time stamps")->capture_default_str();
  showcase->add_option("--mat-rate", sc.mat_rate, "Rate [Hz] for MAT-files without dt")->capture_default_str();
  showcase->add_option("--glitches", sc.glitches, "Glitch policy (see learn --help)")->capture_default_str();

  // models
  CLI::App* models = app.add_subcommand("models", "List the registered models and their options");
  bool models_json = false;
  models->add_flag("--json", models_json,
                   "As JSON: the models (options with defaults, bounds and help), the strategies experiments "
                   "compare (with their labels) and the experiment kinds");

  SubcommandHooks hooks;
  AddExperimentCommands(app, &hooks);
  AddTuneCommand(app, &hooks);
  AddProfileCommand(app, &hooks);
  AddFitReportCommand(app, &hooks);

  try {
    try {
      app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
      return app.exit(e);
    }
    if (learn->parsed()) {
      CheckOutputPath(learn_out);
      LearnRequest request;
      std::vector<Demonstration>& demos = request.demos;
      if (learn_demos_opt->count() > 0) {
        if (learn->count("--index") > 0) throw InputError("--demos and --index exclude each other");
        for (int index : ParseDemoIndices(learn_demos, CountDemonstrations(learn_demo))) {
          PrepareOptions po = learn_demo_flags.Options();
          po.load.index = index;
          demos.push_back(PrepareDemonstration(learn_demo, po, &request.notes));
        }
      } else {
        demos.push_back(PrepareDemonstration(learn_demo, learn_demo_flags.Options(), &request.notes));
      }
      CeresFitSummary summary;
      const Primitive p = model_flags.Learn(fit_flags, &request, &summary);
      const std::vector<std::string>& notes = p.info().notes;
      SaveModel(learn_out, p);
      for (const auto& n : notes) std::printf("note: %s\n", n.c_str());
      const FitInfo& fit = p.info().fit;
      std::printf("%s\n", FitInfoBrief(fit).c_str());
      if (!fit.converged)
        std::fprintf(stderr, "revdmp: warning: the fit did not converge (%s); %s holds the best model so far, marked "
                     "as such\n", fit.message.c_str(), learn_out.c_str());
      int samples = 0;
      for (const auto& d : demos) samples += d.samples();
      std::printf("learned %s from %s%s: %d DOFs, %d samples, %.4g s -> %s\n", p.kind().c_str(),
                  demos.front().source.c_str(),
                  demos.size() > 1 ? (" and " + std::to_string(demos.size() - 1) + " more").c_str() : "",
                  demos.front().dofs(), samples, p.duration(), learn_out.c_str());
      return 0;
    }
    if (rollout->parsed()) {
      CheckOutputPath(ro_out);
      const Primitive p = LoadModel(ro_model);
      RolloutOptions o;
      o.dt = ro_dt;
      o.duration = ro_duration;
      o.schedule = SpeedSchedule::Parse(ro_schedule);
      if (!ro_goal.empty()) o.goal = ParseVector("--goal", ro_goal);
      if (!ro_start.empty()) o.start = ParseVector("--start", ro_start);
      const int D = static_cast<int>(p.dof_names().size());
      if (o.goal && o.goal->size() != D)
        throw InputError("--goal has " + std::to_string(o.goal->size()) + " values; the model has " + std::to_string(D) + " DOFs");
      if (o.start && o.start->size() != D)
        throw InputError("--start has " + std::to_string(o.start->size()) + " values; the model has " + std::to_string(D) + " DOFs");
      ro_integ.Apply(&o);
      if (!ro_profile.empty()) {
        if (rollout->count("--lambda-schedule") || o.goal || o.start) throw InputError("--speed-profile excludes --lambda-schedule, --goal and --start (the profile was planned for its own)");
        const SpeedProfileFile sp = LoadSpeedProfile(ro_profile);
        if (sp.dof_names != p.dof_names()) throw InputError(ro_profile + " was planned for other DOFs than " + ro_model + "'s");
        UseSpeedProfile(sp, &o);
      }
      auto sys = p.MakeSystem();
      const Trajectory tr = Rollout(*sys, o);
      WriteTrajectoryCsv(ro_out, tr.dof_names, tr.t, tr.y);
      std::printf("%ld samples, %s: %ld steps, %ld RHS evaluations -> %s\n", static_cast<long>(tr.t.size()),
                  tr.integrator.c_str(), tr.stats.steps, tr.stats.rhs_evaluations, ro_out.c_str());
      return 0;
    }
    if (evaluate->parsed()) {
      const Primitive p = LoadModel(ev_model);
      std::vector<std::string> notes;
      const Demonstration demo = PrepareDemonstration(ev_demo, ev_demo_flags.Options(), &notes);
      if (demo.dofs() != static_cast<int>(p.dof_names().size()))
        throw InputError(ev_demo + " has " + std::to_string(demo.dofs()) + " DOFs; the model has " +
                         std::to_string(p.dof_names().size()));
      RolloutOptions o;
      ev_integ.Apply(&o);
      auto sys = p.MakeSystem();
      std::printf("%s on %s (%s):\n", p.kind().c_str(), demo.source.c_str(), FitInfoBrief(p.info().fit).c_str());
      double lambda = 1.0;
      if (ev_lambda == "auto") {
        lambda = p.duration() / demo.duration();
      } else {
        char* end = nullptr;
        lambda = std::strtod(ev_lambda.c_str(), &end);
        if (ev_lambda.empty() || end != ev_lambda.c_str() + ev_lambda.size() || !(lambda > 0.0) || !std::isfinite(lambda))
          throw InputError("--lambda: '" + ev_lambda + "' is neither auto nor a finite number > 0");
      }
      if (lambda != 1.0) std::printf("  at lambda = %.6g\n", lambda);
      const Reproduction r = Reproduce(*sys, demo, o, lambda);
      PrintErrors(r.dofs);
      if (r.orientation)
        std::printf("  orientation %s (angle of q_demo^-1 q): RMSE %.4f deg, max %.4f deg, end %.4f deg\n",
                    r.orientation->name.c_str(), r.orientation->rmse_deg, r.orientation->max_deg, r.orientation->end_deg);
      return 0;
    }
    if (models->parsed()) {
      if (models_json) {
        nlohmann::json kinds = nlohmann::json::array();
        for (const ExperimentKind* k : RegisteredExperimentKinds())
          kinds.push_back({{"name", k->name}, {"description", k->description}});
        const nlohmann::json all = {{"models", DescribeModels()},
                                    {"strategies", DescribeStrategies()},
                                    {"experiment_kinds", kinds}};
        std::printf("%s\n", all.dump(1).c_str());
        return 0;
      }
      for (const ModelDescriptor* d : RegisteredModels()) {
        std::printf("%s  (%s)\n  %s\n", d->name.c_str(), d->label.c_str(), d->description.c_str());
        for (const OptionSpec& o : d->options)
          std::printf("    %-26s %-7s default %-10s %-22s %s\n", o.Flag().c_str(), ToString(o.type).c_str(),
                      FormatOptionValue(o.default_value).c_str(), o.BoundsText().c_str(), o.help.c_str());
      }
      return 0;
    }
    if (synth->parsed()) {
      WriteSynthData(synth_dir, synth_seed);
      std::printf("wrote synthetic data to %s\n", synth_dir.c_str());
      return 0;
    }
    if (showcase->parsed()) {
      return RunShowcase(sc, std::cout);
    }
    for (auto& [sub, action] : hooks.commands) {
      if (sub->parsed()) return action();
    }
  } catch (const InputError& e) {
    std::fprintf(stderr, "revdmp: error: %s\n", e.what());
    return 2;
  } catch (const NumericalError& e) {
    std::fprintf(stderr, "revdmp: numerical error: %s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "revdmp: error: %s\n", e.what());
    return 4;
  }
  return 1;
}

}  // namespace revdmp
