// The real-time step never allocates: every heap allocation of the process
// is counted while a flag is set.
// - Normal builds interpose glibc's allocator in this test binary (malloc,
//   calloc, realloc; operator new calls malloc).
// - Under AddressSanitizer the interposition would replace ASan's own malloc
//   while its free stays in place (memory from glibc freed by ASan: the
//   binary crashed in ASan's start-up, before any test), so the count comes
//   from ASan's allocator hooks instead, which see every allocation it makes.
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>

#include "model_fixtures.hpp"
#include "revdmp/dmp.hpp"
#include "revdmp/fixed_step.hpp"
#include "revdmp/rdmp.hpp"
#include "revdmp/orientation_dmp.hpp"
#include "revdmp/pose.hpp"

#if defined(__SANITIZE_ADDRESS__)
#define REVDMP_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define REVDMP_ASAN 1
#endif
#endif

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
void CountOne() {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

#ifdef REVDMP_ASAN
// Declared here: gcc 12 ships <sanitizer/asan_interface.h> but not
// <sanitizer/allocator_interface.h>; libasan (gcc and clang) exports it.
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, size_t),
                                                         void (*free_hook)(const volatile void*));
namespace {
void OnMalloc(const volatile void*, size_t) { CountOne(); }
void OnFree(const volatile void*) {}
// Installed before main (static initialisation of this file).
const int g_hooks_installed = __sanitizer_install_malloc_and_free_hooks(OnMalloc, OnFree);
}  // namespace
#else
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
}

extern "C" {
void* malloc(size_t n) {
  CountOne();
  return __libc_malloc(n);
}
void* calloc(size_t a, size_t b) {
  CountOne();
  return __libc_calloc(a, b);
}
void* realloc(void* p, size_t n) {
  CountOne();
  return __libc_realloc(p, n);
}
}
#endif

namespace revdmp {
namespace {

struct CountAllocations {
  CountAllocations() {
    g_allocations = 0;
    g_counting = true;
  }
  ~CountAllocations() { g_counting = false; }
  long count() const { return g_allocations.load(); }
};

TEST(Allocation, CounterSeesAllocations) {
  // The test would be vacuous if the interposition (or ASan's hooks) did not work.
#ifdef REVDMP_ASAN
  ASSERT_NE(g_hooks_installed, 0) << "ASan refused the allocator hooks";
#endif
  long n;
  {
    CountAllocations c;
    void* volatile p = std::malloc(64);
    std::free(p);
    auto* q = new std::vector<double>(100);
    delete q;
    n = c.count();
  }
  EXPECT_GE(n, 3);
}

template <typename System, typename Model>
void StepWithChangingInputs(const Model& model, FixedStepMethod method) {
  System sys(model);
  FixedStepIntegrator integ(method, 0.008);
  Eigen::VectorXd x(sys.state_size());
  sys.InitialState(x);
  integ.Reset(sys, 0.0, x);
  Eigen::VectorXd goal = sys.goal();
  long allocations;
  {
    CountAllocations c;
    for (int k = 0; k < 1000; ++k) {
      sys.SetSpeed(k < 500 ? 1.0 : -0.5 + 0.001 * (k - 500));  // forward, then back through zero
      goal(0) += 1e-4;
      sys.SetGoal(goal);
      ASSERT_TRUE(integ.Step(0.008));
    }
    allocations = c.count();
  }
  EXPECT_EQ(allocations, 0) << "heap allocations in 1000 steps of " << ToString(method);
}

TEST(Allocation, RdmpStepIsAllocationFree) {
  const RdmpModel m = LearnRdmp(testing::InsertionDemo(), {});
  StepWithChangingInputs<RdmpSystem>(m, FixedStepMethod::kRk4);
  StepWithChangingInputs<RdmpSystem>(m, FixedStepMethod::kEuler);
}

TEST(Allocation, DmpStepIsAllocationFree) {
  const DmpModel m = LearnDmp(testing::InsertionDemo(), {});
  StepWithChangingInputs<DmpSystem>(m, FixedStepMethod::kRk4);
  StepWithChangingInputs<DmpSystem>(m, FixedStepMethod::kEuler);
}

TEST(Allocation, JacobianAndRootsAreAllocationFree) {
  const RdmpModel m = LearnRdmp(testing::InsertionDemo(), {});
  RdmpSystem sys(m);
  Eigen::VectorXd x(sys.state_size()), g(sys.num_roots());
  Eigen::MatrixXd J(sys.state_size(), sys.state_size());
  sys.InitialState(x);
  CountAllocations c;
  sys.Jacobian(0.0, x, J);
  sys.Roots(0.0, x, g);
  EXPECT_EQ(c.count(), 0);
}

// The pose systems (positions + one orientation): the insertion positions and
// a rotation-vector orientation turning through pi.
Demonstration PoseInsertionDemo() {
  Demonstration d = testing::InsertionDemo();
  const int K = d.samples();
  d.y.conservativeResize(K, 6);
  for (int k = 0; k < K; ++k) {
    const double a = 2.9 + 0.4 * testing::MinJerk(d.t(k) / d.duration());
    d.y.row(k).tail<3>() = QuatLog(QuatExp(a * Eigen::Vector3d(0.0, 0.6, 0.8))).transpose();
  }
  for (const char* n : {"rx", "ry", "rz"}) d.dof_names.push_back(n);
  return d;
}

TEST(Allocation, PoseStepIsAllocationFree) {
  for (OrientationForm f : {OrientationForm::kLogComponents, OrientationForm::kAngularVelocity}) {
    PoseOptions o;
    o.form = f;
    const PoseModel m = LearnPose(PoseInsertionDemo(), o);
    StepWithChangingInputs<PoseSystem>(m, FixedStepMethod::kRk4);
    StepWithChangingInputs<PoseSystem>(m, FixedStepMethod::kEuler);
    PoseSystem sys(m);
    Eigen::VectorXd x(sys.state_size()), g(sys.num_roots()), y(sys.dofs());
    sys.InitialState(x);
    CountAllocations c;
    sys.Roots(0.0, x, g);
    sys.PositionsOf(x, y);
    EXPECT_EQ(c.count(), 0);
  }
  const QuaternionDmpModel q = LearnQuaternionDmp(PoseInsertionDemo(), {});
  StepWithChangingInputs<QuaternionDmpSystem>(q, FixedStepMethod::kRk4);
}

}  // namespace
}  // namespace revdmp
