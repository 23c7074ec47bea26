// Model files: versioned JSON. See model_json.hpp.
#include "revdmp/models/model_json.hpp"

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "revdmp/error.hpp"
#include "revdmp/io/demo_io.hpp"
#include "revdmp/models/registry.hpp"

namespace revdmp {

using nlohmann::json;

std::string ModelToJson(const Primitive& p) {
  json j = FindModel(p.kind()).to_json(p);
  j["format"] = "revdmp-model";
  j["version"] = kModelFormatVersion;
  j["kind"] = p.kind();
  return j.dump(1) + "\n";
}

Primitive ModelFromJson(const std::string& text, const std::string& origin) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for "1e999"
    throw InputError(origin + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  JsonReader root(j, origin, "");
  if (!j.is_object()) throw InputError(origin + ": a model file must hold a JSON object");
  if (root.At("format").String() != "revdmp-model") root.At("format").Fail("must be \"revdmp-model\"");
  const int version = root.At("version").Int();
  if (version != kModelFormatVersion) {
    throw InputError(origin + ": model format version " + std::to_string(version) +
                     " is not supported (this build reads version " + std::to_string(kModelFormatVersion) + ")");
  }
  const std::string kind = root.At("kind").String();
  const ModelDescriptor* d = nullptr;
  for (const ModelDescriptor* m : RegisteredModels())
    if (m->name == kind) d = m;
  if (!d) root.At("kind").Fail("has unknown value '" + kind + "' (registered models: " + RegisteredModelNames() + ")");
  try {
    return d->from_json(root);
  } catch (const InputError& e) {
    const std::string what = e.what();
    if (what.rfind(origin + ":", 0) == 0) throw;
    throw InputError(origin + ": " + what);
  }
}

void SaveModel(const std::string& path, const Primitive& p) { WriteFileAtomically(path, ModelToJson(p)); }

Primitive LoadModel(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open model file '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError("cannot read model file '" + path + "'");
  const std::string text = ss.str();
  if (text.size() > (size_t{256} << 20)) throw InputError("model file '" + path + "' is larger than 256 MiB");
  return ModelFromJson(text, path);
}

}  // namespace revdmp
