// The built-in model descriptors (registered by registry.cpp) and their
// option tables (for code that needs the typed options struct).
#pragma once

#include "revdmp/dmp.hpp"
#include "revdmp/models/registry.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/sd_dmp.hpp"

namespace revdmp {

struct PoseModel;
struct QuaternionDmpModel;

ModelDescriptor DmpDescriptor();
ModelDescriptor RdmpDescriptor();
ModelDescriptor SdDescriptor();
// The pose models (pose_descriptor.cpp; docs/orientation.md).
ModelDescriptor PoseDescriptor();
ModelDescriptor QuaternionDmpDescriptor();

/// A primitive of the built-in kind that executes the model.
Primitive MakePrimitive(DmpModel m);
Primitive MakePrimitive(RdmpModel m);
Primitive MakePrimitive(SdDmpModel m);
Primitive MakePrimitive(PoseModel m);
Primitive MakePrimitive(QuaternionDmpModel m);

const OptionTable<DmpOptions>& DmpOptionTable();
const OptionTable<RdmpOptions>& RdmpOptionTable();
const OptionTable<SdDmpOptions>& SdOptionTable();

}  // namespace revdmp
