// Model descriptors: each model is defined once, here, by a descriptor —
// its name, its options as data (options.hpp), how it learns, and how it
// reads and writes its model file. The CLI's flags and --help, the
// experiment configs' TOML sections, the Python keyword arguments, model
// files and the labels of the analysis all come from the registered
// descriptors (`revdmp models --json` prints them). docs/extending.md shows
// how to add one.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "revdmp/demonstration.hpp"
#include "revdmp/models/json_reader.hpp"
#include "revdmp/options.hpp"
#include "revdmp/primitive.hpp"
#include "revdmp/solvers/ceres_fit.hpp"

namespace revdmp {

/// How the parameters are fitted: the closed-form regressions (lwr, ls) or
/// a Ceres refinement (ceres-target, ceres-trajectory) with its options.
struct FitSettings {
  FitMethod method = FitMethod::kLeastSquares;
  /// The regression a Ceres method starts from (lwr and ls are their own).
  RegressionMethod start = RegressionMethod::kLeastSquares;
  CeresFitOptions ceres;
  /// The regression that computes (lwr, ls) or starts (Ceres) the fit.
  RegressionMethod Regression() const {
    if (method == FitMethod::kLwr) return RegressionMethod::kLwr;
    if (method == FitMethod::kLeastSquares) return RegressionMethod::kLeastSquares;
    return start;
  }
};

/// What to learn from.
struct LearnRequest {
  std::vector<Demonstration> demos;  // one, or several for a multi-demonstration model
  OptionValues options;              // by the descriptor's option names; the rest default
  FitSettings fit;
  std::vector<std::string> notes;    // prepended to LearnInfo::notes (e.g. glitches repaired)
};

struct ModelDescriptor {
  std::string name;         // --model, TOML section, Python model=, model files' "kind"
  std::string label;        // tables and plots
  std::string description;  // --help and `revdmp models`
  /// Runs backwards (lambda < 0) along its own path.
  bool reversible = false;
  /// Learns from several demonstrations at once.
  bool multi_demo = false;
  std::vector<OptionSpec> options;
  std::vector<FitMethod> fit_methods = {FitMethod::kLwr, FitMethod::kLeastSquares};

  /// Learns. Options are already checked against `options`.
  std::function<Primitive(const LearnRequest&, CeresFitSummary*)> learn;
  /// The model file's kind-specific fields (added to the common envelope
  /// {"format", "version", "kind"}), and back. `from_json` throws InputError
  /// naming the field (JsonReader does).
  std::function<nlohmann::json(const Primitive&)> to_json;
  std::function<Primitive(const JsonReader&)> from_json;
  /// The option values a learned model was made with (resolved).
  std::function<OptionValues(const Primitive&)> options_of;

  const OptionSpec* FindOption(const std::string& name) const;
};

/// Adds a descriptor; throws std::invalid_argument if the name is taken or
/// a function is missing. The built-in models (dmp, rdmp, sd) are always
/// registered.
void RegisterModel(ModelDescriptor d);
/// The descriptor of `name`; throws InputError listing the registered names.
const ModelDescriptor& FindModel(const std::string& name);
/// Every registered descriptor, built-in ones first, in registration order.
std::vector<const ModelDescriptor*> RegisteredModels();
/// "dmp, rdmp, sd, ..."
std::string RegisteredModelNames();

/// Learns model `model`: checks the options (names, types, bounds: an
/// InputError names the model, the option and its bounds), the fit method
/// and the number of demonstrations, then calls the descriptor.
Primitive Learn(const std::string& model, const LearnRequest& request, CeresFitSummary* summary = nullptr);
Primitive Learn(const std::string& model, const std::vector<Demonstration>& demos, const OptionValues& options = {},
                const FitSettings& fit = {}, CeresFitSummary* summary = nullptr);

/// The options the model was learned with (every option of its descriptor).
OptionValues OptionsOf(const Primitive& p);

/// Every descriptor as JSON (for `revdmp models --json` and the analysis).
nlohmann::json DescribeModels();

}  // namespace revdmp
