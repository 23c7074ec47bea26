// The model registry. See registry.hpp.
#include "revdmp/models/registry.hpp"

#include <algorithm>
#include <mutex>
#include <stdexcept>

#include "revdmp/models/builtin.hpp"

namespace revdmp {

namespace {

struct Registry {
  std::mutex mutex;
  std::vector<std::unique_ptr<const ModelDescriptor>> models;  // stable addresses
};

Registry& TheRegistry() {
  static Registry* r = [] {
    auto* reg = new Registry;  // never destroyed: descriptors outlive static destructors
    for (ModelDescriptor d : {DmpDescriptor(), RdmpDescriptor(), SdDescriptor(), PoseDescriptor(),
                              QuaternionDmpDescriptor()})
      reg->models.push_back(std::make_unique<const ModelDescriptor>(std::move(d)));
    return reg;
  }();
  return *r;
}

std::string FitNames(const ModelDescriptor& d) {
  std::string s;
  for (FitMethod m : d.fit_methods) s += (s.empty() ? "" : ", ") + ToString(m);
  return s;
}

}  // namespace

const OptionSpec* ModelDescriptor::FindOption(const std::string& option) const {
  for (const auto& o : options)
    if (o.name == option) return &o;
  return nullptr;
}

void RegisterModel(ModelDescriptor d) {
  if (d.name.empty()) throw std::invalid_argument("RegisterModel: a model needs a name");
  if (!d.learn || !d.to_json || !d.from_json || !d.options_of)
    throw std::invalid_argument("RegisterModel: model '" + d.name + "' lacks learn, to_json, from_json or options_of");
  Registry& r = TheRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  for (const auto& m : r.models)
    if (m->name == d.name) throw std::invalid_argument("RegisterModel: model '" + d.name + "' is already registered");
  r.models.push_back(std::make_unique<const ModelDescriptor>(std::move(d)));
}

std::vector<const ModelDescriptor*> RegisteredModels() {
  Registry& r = TheRegistry();
  std::lock_guard<std::mutex> lock(r.mutex);
  std::vector<const ModelDescriptor*> out;
  for (const auto& m : r.models) out.push_back(m.get());
  return out;
}

std::string RegisteredModelNames() {
  std::string s;
  for (const ModelDescriptor* d : RegisteredModels()) s += (s.empty() ? "" : ", ") + d->name;
  return s;
}

const ModelDescriptor& FindModel(const std::string& name) {
  for (const ModelDescriptor* d : RegisteredModels())
    if (d->name == name) return *d;
  throw InputError("unknown model '" + name + "' (registered: " + RegisteredModelNames() + ")");
}

Primitive Learn(const std::string& model, const LearnRequest& request, CeresFitSummary* summary) {
  const ModelDescriptor& d = FindModel(model);
  const std::string context = "model '" + d.name + "'";
  if (request.demos.empty()) throw InputError(context + ": no demonstration to learn from");
  if (request.demos.size() > 1 && !d.multi_demo)
    throw InputError(context + " learns from one demonstration (" + std::to_string(request.demos.size()) + " given)");
  if (std::find(d.fit_methods.begin(), d.fit_methods.end(), request.fit.method) == d.fit_methods.end())
    throw InputError(context + ": fit method '" + ToString(request.fit.method) + "' is not available (valid: " +
                     FitNames(d) + ")");
  for (const auto& [name, value] : request.options.values()) {
    const OptionSpec* spec = d.FindOption(name);
    if (!spec) {
      std::string valid;
      for (const auto& o : d.options) valid += (valid.empty() ? "" : ", ") + o.name;
      throw InputError(context + ": unknown option '" + name + "' (valid: " + valid + ")");
    }
    const std::string err = spec->Check(spec->Convert(value));
    if (!err.empty()) throw InputError(context + ": " + err);
  }
  Primitive p = d.learn(request, summary);
  if (p.empty() || p.kind() != d.name)
    throw std::logic_error("model '" + d.name + "': learn returned a model of another kind");
  return p;
}

Primitive Learn(const std::string& model, const std::vector<Demonstration>& demos, const OptionValues& options,
                const FitSettings& fit, CeresFitSummary* summary) {
  LearnRequest r;
  r.demos = demos;  // a copy: callers that keep no demonstrations move them into a LearnRequest
  r.options = options;
  r.fit = fit;
  return Learn(model, r, summary);
}

OptionValues OptionsOf(const Primitive& p) { return FindModel(p.kind()).options_of(p); }

nlohmann::json DescribeModels() {
  nlohmann::json out = nlohmann::json::array();
  for (const ModelDescriptor* d : RegisteredModels()) {
    nlohmann::json opts = nlohmann::json::array();
    for (const auto& o : d->options) {
      nlohmann::json e = {{"name", o.name}, {"type", ToString(o.type)}, {"flag", o.Flag()},
                          {"default", FormatOptionValue(o.default_value)}, {"bounds", o.BoundsText()},
                          {"help", o.help}};
      if (o.type == OptionType::kChoice) e["choices"] = o.choices;
      opts.push_back(e);
    }
    nlohmann::json fits = nlohmann::json::array();
    for (FitMethod m : d->fit_methods) fits.push_back(ToString(m));
    out.push_back({{"name", d->name},
                   {"label", d->label},
                   {"description", d->description},
                   {"reversible", d->reversible},
                   {"multi_demo", d->multi_demo},
                   {"fit_methods", fits},
                   {"options", opts}});
  }
  return out;
}

}  // namespace revdmp
