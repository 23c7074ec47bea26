// Process-wide allocator policy of revdmp's programs (the CLI, the
// benchmarks). glibc returns freed memory to the system: blocks above the
// mmap threshold are unmapped on free and the heap's top is trimmed, so a
// program that learns one large demonstration after another (a sweep, a
// benchmark loop) faults every page of its buffers in again each time
// (the cost: docs/benchmarks.md §4). With the policy, freed memory up to
// kRetainBytes stays with the process and is reused.
// A library call does not set it (it is the program's choice); programs
// embedding revdmp can call RetainFreedMemory() themselves.
#pragma once

#include <cstddef>

namespace revdmp {

/// Freed memory the process keeps instead of returning it (the trim
/// threshold), and the size from which blocks are mapped on their own (the
/// largest mmap threshold glibc accepts on 64-bit systems, 32 MB).
constexpr size_t kRetainBytes = size_t{512} << 20;
constexpr size_t kMmapThresholdBytes = size_t{32} << 20;

/// Sets the policy (glibc: mallopt M_MMAP_THRESHOLD and M_TRIM_THRESHOLD),
/// unless REVDMP_MALLOC_DEFAULT=1 is in the environment (to compare).
/// Returns whether it was applied (false on other C libraries, or under a
/// sanitizer's allocator, where mallopt does nothing).
bool RetainFreedMemory();

/// Whether this build allocates through a sanitizer's allocator (GCC's
/// __SANITIZE_ADDRESS__ / __SANITIZE_THREAD__, clang's __has_feature): the
/// policy does not apply there.
bool SanitizerAllocator();

}  // namespace revdmp
