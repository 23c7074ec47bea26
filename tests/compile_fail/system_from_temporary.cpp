// An execution system refers to its model, so one made from a temporary model
// would dangle: that must not compile. tests/compile_fail/CMakeLists.txt
// compiles this file once per system (SYSTEM, LEARN, OPTIONS) with
// REVDMP_FROM_TEMPORARY defined, which must fail on the deleted constructor,
// and once without, the control: the same code from a named model compiles.
#include <revdmp/dmp.hpp>
#include <revdmp/rdmp.hpp>
#include <revdmp/sd_dmp.hpp>

namespace revdmp {

double Duration(const Demonstration& demo) {
#ifdef REVDMP_FROM_TEMPORARY
  SYSTEM system(LEARN(demo, OPTIONS{}));
#else
  const auto model = LEARN(demo, OPTIONS{});
  SYSTEM system(model);
#endif
  return system.nominal_duration();
}

}  // namespace revdmp
