// Primitive: any learned movement primitive (reversible or classic DMP), as
// stored in a model file, with a factory for its execution system.
#pragma once

#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "revdmp/dmp.hpp"
#include "revdmp/rdmp.hpp"

namespace revdmp {

enum class ModelKind { kRdmp, kDmp };
std::string ToString(ModelKind k);
bool FromString(const std::string& s, ModelKind* k);

struct Primitive {
  std::variant<RdmpModel, DmpModel> model;

  ModelKind kind() const { return model.index() == 0 ? ModelKind::kRdmp : ModelKind::kDmp; }
  const std::vector<std::string>& dof_names() const;
  double duration() const;
  const LearnInfo& info() const;
  /// A new execution system referencing this primitive (which must outlive it).
  std::unique_ptr<MovementSystem> MakeSystem() const;
};

}  // namespace revdmp
