// Primitive: any learned movement primitive (a model of any registered kind,
// see models/registry.hpp), shared and immutable, with a factory for its
// execution systems. A system made here shares ownership of the model, so it
// cannot outlive it.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "revdmp/movement_system.hpp"
#include "revdmp/rdmp.hpp"  // LearnInfo

namespace revdmp {

/// A learned model. Immutable once made; many threads may execute it at once
/// (each with its own system).
class LearnedModel : public std::enable_shared_from_this<LearnedModel> {
 public:
  virtual ~LearnedModel() = default;
  /// The name of the model's descriptor ("rdmp", "dmp", "sd", ...).
  virtual const std::string& kind() const = 0;
  virtual const std::vector<std::string>& dof_names() const = 0;
  /// Demonstrated duration T [s].
  virtual double duration() const = 0;
  virtual const LearnInfo& info() const = 0;
  /// A new execution system; it keeps this model alive.
  virtual std::unique_ptr<MovementSystem> MakeSystem() const = 0;
};

/// A LearnedModel holding a model struct M (RdmpModel, DmpModel, ...).
template <typename M>
class TypedModel : public LearnedModel {
 public:
  const M& get() const { return m_; }
  const std::vector<std::string>& dof_names() const override { return m_.dof_names; }
  double duration() const override { return m_.duration; }
  const LearnInfo& info() const override { return m_.info; }

 protected:
  explicit TypedModel(M m) : m_(std::move(m)) {}
  M m_;
};

/// System `Sys` (constructed from a const M&) that co-owns its model.
template <typename Sys>
class OwningSystem final : public Sys {
 public:
  template <typename M>
  OwningSystem(std::shared_ptr<const LearnedModel> owner, const M& m) : Sys(m), owner_(std::move(owner)) {}

 private:
  std::shared_ptr<const LearnedModel> owner_;
};

/// The model M of kind `kind`, executed by `Sys`.
template <typename M, typename Sys>
class ModelOf final : public TypedModel<M> {
 public:
  ModelOf(std::string kind, M m) : TypedModel<M>(std::move(m)), kind_(std::move(kind)) {}
  const std::string& kind() const override { return kind_; }
  std::unique_ptr<MovementSystem> MakeSystem() const override {
    return std::make_unique<OwningSystem<Sys>>(this->shared_from_this(), this->m_);
  }

 private:
  std::string kind_;
};

struct Primitive {
  std::shared_ptr<const LearnedModel> model;

  /// A primitive of kind `kind` holding `m`, executed by Sys.
  template <typename Sys, typename M>
  static Primitive Make(std::string kind, M m) {
    return Primitive{std::make_shared<const ModelOf<M, Sys>>(std::move(kind), std::move(m))};
  }
  /// The model struct if this primitive holds an M, else nullptr.
  template <typename M>
  const M* As() const {
    const auto* t = dynamic_cast<const TypedModel<M>*>(model.get());
    return t ? &t->get() : nullptr;
  }

  bool empty() const { return !model; }
  const std::string& kind() const { return Checked().kind(); }
  const std::vector<std::string>& dof_names() const { return Checked().dof_names(); }
  double duration() const { return Checked().duration(); }
  const LearnInfo& info() const { return Checked().info(); }
  /// A new execution system; it keeps the model alive.
  std::unique_ptr<MovementSystem> MakeSystem() const { return Checked().MakeSystem(); }

 private:
  const LearnedModel& Checked() const {
    if (!model) throw std::logic_error("Primitive: no model");
    return *model;
  }
};

}  // namespace revdmp
