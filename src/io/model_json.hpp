// Model files: versioned JSON.
//
//   { "format": "revdmp-model", "version": 1, "kind": "rdmp" | "dmp",
//     "dof_names": [...], "duration": T, "options": {...}, "basis": {"centres":
//     [...], "widths": [...]}, "dofs": [{"y0","g","range","amplitude","scaled"}],
//     "weights_fwd": [[...]...], "weights_rev": ..., "learn_info": {...} }
//
// Loading checks every field and names the first problem ("model.json: field
// 'basis.widths' has 49 values; expected 50"). A different format version is
// refused with both versions named.
#pragma once

#include <string>

#include "revdmp/primitive.hpp"

namespace revdmp {

constexpr int kModelFormatVersion = 1;

std::string ModelToJson(const Primitive& p);
/// `origin` names the source in error messages.
Primitive ModelFromJson(const std::string& text, const std::string& origin);

void SaveModel(const std::string& path, const Primitive& p);  // atomic
Primitive LoadModel(const std::string& path);

}  // namespace revdmp
