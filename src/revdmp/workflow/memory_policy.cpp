// Allocator policy of revdmp's programs. See memory_policy.hpp.
#include "revdmp/workflow/memory_policy.hpp"

#include <cstdlib>
#include <cstring>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define REVDMP_SANITIZER_ALLOCATOR 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define REVDMP_SANITIZER_ALLOCATOR 1
#endif
#endif

namespace revdmp {

bool SanitizerAllocator() {
#if defined(REVDMP_SANITIZER_ALLOCATOR)
  return true;
#else
  return false;
#endif
}

bool RetainFreedMemory() {
  const char* env = std::getenv("REVDMP_MALLOC_DEFAULT");
  if (env && std::strcmp(env, "1") == 0) return false;
#if defined(__GLIBC__) && !defined(REVDMP_SANITIZER_ALLOCATOR)
  // Both or neither: mallopt returns 1 on success.
  return mallopt(M_MMAP_THRESHOLD, static_cast<int>(kMmapThresholdBytes)) == 1 &&
         mallopt(M_TRIM_THRESHOLD, static_cast<int>(kRetainBytes)) == 1;
#else
  return false;
#endif
}

}  // namespace revdmp
