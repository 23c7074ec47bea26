// Primitive. See primitive.hpp.
#include "revdmp/primitive.hpp"

namespace revdmp {

std::string ToString(ModelKind k) { return k == ModelKind::kRdmp ? "rdmp" : "dmp"; }
bool FromString(const std::string& s, ModelKind* k) {
  if (s == "rdmp") { *k = ModelKind::kRdmp; return true; }
  if (s == "dmp") { *k = ModelKind::kDmp; return true; }
  return false;
}

const std::vector<std::string>& Primitive::dof_names() const {
  return std::visit([](const auto& m) -> const std::vector<std::string>& { return m.dof_names; }, model);
}
double Primitive::duration() const {
  return std::visit([](const auto& m) { return m.duration; }, model);
}
const LearnInfo& Primitive::info() const {
  return std::visit([](const auto& m) -> const LearnInfo& { return m.info; }, model);
}
std::unique_ptr<MovementSystem> Primitive::MakeSystem() const {
  if (const auto* r = std::get_if<RdmpModel>(&model)) return std::make_unique<RdmpSystem>(*r);
  return std::make_unique<DmpSystem>(std::get<DmpModel>(model));
}

}  // namespace revdmp
