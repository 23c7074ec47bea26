// A structural check of MATLAB level-5 MAT-files, run before matio reads one.
//
// matio 1.5.23 (Debian 12) trusts what a file declares: it returns a matrix
// whose data element has an unknown type without reading it (uninitialised
// memory as positions), allocates and walks field tables of any declared
// size, and recurses into any depth of nesting. CheckMatV5Structure walks
// every data element of the file (inflating compressed variables, bounded)
// and refuses, with a message naming the variable path and the byte offset:
//   - a data element of a type the format does not define (not 1-7, 9, 12-18),
//   - an element longer than its enclosing element or the file,
//   - a matrix without the array-flags / dimensions / name sub-elements,
//   - a numeric matrix whose real (or imaginary) part does not hold exactly
//     its declared number of elements,
//   - a cell or struct array holding fewer elements than its dimensions
//     declare, or a struct field-name table that does not fit,
//   - nesting deeper than 32 levels, a compressed variable inflating beyond
//     512 MB, a file larger than 1 GB.
// MAT 7.3 files (HDF5) are not level-5 data elements and are not checked here.
// What the fuzzers found: docs/reliability.md §2.
#pragma once

#include <string>

namespace revdmp {

/// `bytes` is the whole file. Throws InputError naming `path` on a violation.
void CheckMatV5Structure(const std::string& bytes, const std::string& path);

/// Reads the file at `path` (InputError if larger than 1 GB or unreadable)
/// and checks it (a no-op for a 7.3 / HDF5 file).
void CheckMatFileStructure(const std::string& path);

}  // namespace revdmp
