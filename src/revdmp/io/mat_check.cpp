// Structural check of level-5 MAT-files. See mat_check.hpp.
#include "revdmp/io/mat_check.hpp"

#include <sys/stat.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "revdmp/error.hpp"

namespace revdmp {
namespace {

constexpr int kMaxDepth = 32;
constexpr size_t kMaxInflatedBytes = size_t{512} << 20;
constexpr long long kMaxFileBytes = 1ll << 30;
constexpr unsigned long long kNumelSaturated = 1ull << 62;
// matio 1.5.23 writes a char array stored as 8-bit data (MAT_T_UINT8) with its
// size counted as 16-bit characters: the matrix, and every matrix holding it,
// declares up to 8 bytes more than it holds (matio reads its files back). A
// matrix element may therefore end up to 8 bytes past its container; it is
// checked up to the container's end. Other elements must fit exactly.
constexpr size_t kMatrixSlack = 8;

// Data types (MAT-file format, table 1-1).
constexpr uint32_t kMiInt8 = 1, kMiInt32 = 5, kMiUint32 = 6, kMiMatrix = 14, kMiCompressed = 15;
// Array classes (table 1-3).
constexpr uint32_t kMxCell = 1, kMxStruct = 2, kMxObject = 3;

bool KnownType(uint32_t t) { return (t >= 1 && t <= 7) || t == 9 || (t >= 12 && t <= 18); }

size_t NumericSize(uint32_t t) {
  switch (t) {
    case 1: case 2: return 1;
    case 3: case 4: return 2;
    case 5: case 6: case 7: return 4;
    case 9: case 12: case 13: return 8;
    default: return 0;
  }
}

bool NumericClass(uint32_t c) { return c >= 6 && c <= 15; }

// A name from the file, printable and short, for messages.
std::string Printable(const unsigned char* p, size_t n) {
  std::string s;
  for (size_t i = 0; i < n && s.size() < 40; ++i) {
    if (p[i] == 0) break;
    s += (p[i] >= 0x20 && p[i] < 0x7f) ? static_cast<char>(p[i]) : '?';
  }
  return s;
}

struct Tag {
  uint32_t type = 0;
  size_t nbytes = 0;
  size_t data = 0;  // offset of the element's data
  size_t next = 0;  // offset of the next element (after padding)
};

struct Buffer {
  const unsigned char* b;
  size_t size;
  std::string label;  // "the file" / "the compressed data of variable 2"
};

class Checker {
 public:
  Checker(const std::string& path, bool swap) : path_(path), swap_(swap) {}

  void TopLevel(const Buffer& buf) {
    size_t pos = 128;
    int index = 0;
    while (buf.size - pos >= 8) {
      ++index;
      const std::string where = "variable " + std::to_string(index);
      const Tag t = ReadTag(buf, pos, buf.size, where, kMatrixSlack);
      if (t.type == kMiCompressed) {
        const std::string inflated = Inflate(buf.b + t.data, t.nbytes, where, t.data);
        const Buffer ib{reinterpret_cast<const unsigned char*>(inflated.data()), inflated.size(),
                        "the inflated data of " + where};
        const Tag m = ReadTag(ib, 0, ib.size, where, kMatrixSlack);
        if (m.type != kMiMatrix) Fail(where, "compressed element holds a data element of type " + std::to_string(m.type) + ", not a matrix", ib, 0);
        Matrix(ib, m.data, m.data + m.nbytes, 1, where);
      } else if (t.type == kMiMatrix) {
        Matrix(buf, t.data, t.data + t.nbytes, 1, where);
      } else {
        Fail(where, "top-level data element of type " + std::to_string(t.type) + " (expected a matrix)", buf, pos);
      }
      pos = t.next;
    }
  }

 private:
  [[noreturn]] void Fail(const std::string& where, const std::string& what, const Buffer& buf, size_t at) const {
    throw InputError(path_ + ": not a valid MAT-file: " + where + ": " + what + " (byte " + std::to_string(at) + " of " +
                     buf.label + ")");
  }

  uint32_t U32(const unsigned char* p) const {
    uint32_t v;
    std::memcpy(&v, p, 4);
    return swap_ ? __builtin_bswap32(v) : v;
  }

  // `slack`: how many bytes the element's data may run past `end` (see the
  // compressed case in TopLevel).
  Tag ReadTag(const Buffer& buf, size_t pos, size_t end, const std::string& where, size_t slack = 0) const {
    if (end < pos || end - pos < 8) Fail(where, "truncated data element tag", buf, pos);
    const uint32_t w0 = U32(buf.b + pos);
    Tag t;
    if ((w0 >> 16) != 0) {  // small data element: size and type in 4 bytes, data in the next 4
      t.type = w0 & 0xffffu;
      t.nbytes = w0 >> 16;
      if (t.nbytes > 4) Fail(where, "small data element of " + std::to_string(t.nbytes) + " bytes (at most 4)", buf, pos);
      t.data = pos + 4;
      t.next = pos + 8;
    } else {
      t.type = w0;
      t.nbytes = U32(buf.b + pos + 4);
      t.data = pos + 8;
      if (t.nbytes > end - t.data && t.nbytes - (end - t.data) <= slack && (t.type == kMiMatrix))
        t.nbytes = end - t.data;
      if (t.nbytes > end - t.data)
        Fail(where, "data element of " + std::to_string(t.nbytes) + " bytes, but only " + std::to_string(end - t.data) +
                        " remain (truncated or corrupt file)",
             buf, pos);
      const size_t padded = t.type == kMiCompressed ? t.nbytes : (t.nbytes + 7) / 8 * 8;
      t.next = padded > end - t.data ? end : t.data + padded;
    }
    if (!KnownType(t.type))
      Fail(where, "data element of unknown type " + std::to_string(t.type) + " (matio would return it unread)", buf, pos);
    return t;
  }

  std::string Inflate(const unsigned char* p, size_t n, const std::string& where, size_t at) const {
    z_stream zs{};
    if (inflateInit(&zs) != Z_OK) throw InputError(path_ + ": zlib inflateInit failed");
    std::unique_ptr<z_stream, int (*)(z_stream*)> guard(&zs, inflateEnd);
    std::string out;
    out.resize(std::min(kMaxInflatedBytes, std::max<size_t>(4 * n, 1 << 16)));
    zs.next_in = const_cast<unsigned char*>(p);
    zs.avail_in = static_cast<uInt>(n);
    const Buffer file{p, n, "the file"};
    for (;;) {
      if (zs.total_out == out.size()) {
        if (out.size() >= kMaxInflatedBytes)
          Fail(where, "compressed variable inflates to more than " + std::to_string(kMaxInflatedBytes >> 20) + " MB", file, at);
        out.resize(std::min(kMaxInflatedBytes, 2 * out.size()));
      }
      zs.next_out = reinterpret_cast<unsigned char*>(&out[zs.total_out]);
      zs.avail_out = static_cast<uInt>(out.size() - zs.total_out);
      const int r = inflate(&zs, Z_NO_FLUSH);
      if (r == Z_STREAM_END) break;
      if (r == Z_OK) continue;
      if (r == Z_BUF_ERROR && zs.avail_out == 0) continue;  // grow
      Fail(where,
           r == Z_BUF_ERROR ? std::string("compressed data ends before its stream does (truncated file?)")
                            : "compressed data corrupt (zlib: " + std::string(zs.msg ? zs.msg : "error " + std::to_string(r)) + ")",
           Buffer{p, n, "the file"}, at);
    }
    out.resize(zs.total_out);
    return out;
  }

  void Matrix(const Buffer& buf, size_t begin, size_t end, int depth, std::string where) {
    if (depth > kMaxDepth) Fail(where, "cells / structs nested deeper than " + std::to_string(kMaxDepth) + " levels", buf, begin);
    if (begin == end) return;  // an empty element (e.g. an empty cell)
    size_t pos = begin;
    const Tag flags = ReadTag(buf, pos, end, where);
    if (flags.type != kMiUint32 || flags.nbytes != 8) Fail(where, "matrix without its array flags", buf, pos);
    const uint32_t f0 = U32(buf.b + flags.data);
    const uint32_t cls = f0 & 0xffu;
    const bool complex = (f0 & 0x800u) != 0;
    pos = flags.next;
    const Tag dims = ReadTag(buf, pos, end, where);
    if (dims.type != kMiInt32 || dims.nbytes < 8 || dims.nbytes % 4 != 0) Fail(where, "matrix without its dimensions", buf, pos);
    unsigned long long numel = 1;
    for (size_t i = 0; i < dims.nbytes / 4; ++i) {
      const int32_t d = static_cast<int32_t>(U32(buf.b + dims.data + 4 * i));
      if (d < 0) Fail(where, "negative dimension " + std::to_string(d), buf, pos);
      const unsigned long long u = static_cast<unsigned long long>(d);
      numel = (u != 0 && numel > kNumelSaturated / u) ? kNumelSaturated : numel * u;
    }
    pos = dims.next;
    const Tag name = ReadTag(buf, pos, end, where);
    if (name.type != kMiInt8) Fail(where, "matrix without its name", buf, pos);
    if (depth == 1 && name.nbytes > 0) where += " (`" + Printable(buf.b + name.data, name.nbytes) + "`)";
    pos = name.next;

    auto children = [&](unsigned long long count, auto label_of) {
      for (unsigned long long i = 0; i < count; ++i) {
        const std::string w = label_of(i);
        if (end - pos < 8)
          Fail(where, "declares " + std::to_string(count) + " elements but holds " + std::to_string(i) + " (truncated?)", buf, pos);
        const Tag c = ReadTag(buf, pos, end, w, kMatrixSlack);
        if (c.type != kMiMatrix) Fail(w, "element of type " + std::to_string(c.type) + ", not a matrix", buf, pos);
        Matrix(buf, c.data, c.data + c.nbytes, depth + 1, w);
        pos = c.next;
      }
    };

    if (NumericClass(cls)) {
      for (int part = 0; part < (complex ? 2 : 1); ++part) {
        const char* what = part == 0 ? "real part" : "imaginary part";
        if (pos == end && numel == 0) return;
        const Tag d = ReadTag(buf, pos, end, where);
        const size_t es = NumericSize(d.type);
        if (es == 0) Fail(where, std::string(what) + " of type " + std::to_string(d.type) + ", not a numeric type", buf, pos);
        if (numel >= kNumelSaturated || d.nbytes != numel * es)
          Fail(where,
               std::string(what) + " holds " + std::to_string(d.nbytes / es) + " values, the dimensions declare " +
                   (numel >= kNumelSaturated ? std::string("more than 2^62") : std::to_string(numel)),
               buf, pos);
        pos = d.next;
      }
    } else if (cls == kMxCell) {
      children(numel, [&](unsigned long long i) { return where + "{" + std::to_string(i + 1) + "}"; });
    } else if (cls == kMxStruct || cls == kMxObject) {
      if (cls == kMxObject) {
        const Tag cn = ReadTag(buf, pos, end, where);
        if (cn.type != kMiInt8) Fail(where, "object without its class name", buf, pos);
        pos = cn.next;
      }
      const Tag len = ReadTag(buf, pos, end, where);
      if (len.type != kMiInt32 || len.nbytes != 4) Fail(where, "struct without its field-name length", buf, pos);
      const int32_t L = static_cast<int32_t>(U32(buf.b + len.data));
      pos = len.next;
      const Tag names = ReadTag(buf, pos, end, where);
      if (names.type != kMiInt8) Fail(where, "struct without its field names", buf, pos);
      if (L <= 0 ? names.nbytes != 0 : names.nbytes % static_cast<size_t>(L) != 0)
        Fail(where, "field-name table of " + std::to_string(names.nbytes) + " bytes for names of " + std::to_string(L) + " bytes", buf, pos);
      const size_t nfields = L > 0 ? names.nbytes / static_cast<size_t>(L) : 0;
      std::vector<std::string> fields;
      for (size_t f = 0; f < nfields; ++f) fields.push_back(Printable(buf.b + names.data + f * static_cast<size_t>(L), static_cast<size_t>(L)));
      pos = names.next;
      const unsigned long long total =
          nfields != 0 && numel > kNumelSaturated / nfields ? kNumelSaturated : numel * nfields;
      children(total, [&](unsigned long long i) {
        return where + (numel > 1 ? "(" + std::to_string(i / nfields + 1) + ")" : std::string()) + "." + fields[i % nfields];
      });
    } else {
      // char, sparse, function handles, opaque: every sub-element well formed.
      while (end - pos >= 8) pos = ReadTag(buf, pos, end, where).next;
    }
  }

  const std::string& path_;
  bool swap_;
};

}  // namespace

void CheckMatV5Structure(const std::string& bytes, const std::string& path) {
  if (bytes.size() < 128) throw InputError(path + ": not a valid MAT-file: shorter than its 128-byte header");
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  // "MI" written as a 16-bit value: read as 'I','M' the file has this machine's
  // (little-endian) byte order, as 'M','I' the other.
  bool swap;
  if (b[126] == 'I' && b[127] == 'M') swap = false;
  else if (b[126] == 'M' && b[127] == 'I') swap = true;
  else throw InputError(path + ": not a valid MAT-file: no level-5 endian indicator");
  uint16_t version;
  std::memcpy(&version, b + 124, 2);
  if (swap) version = __builtin_bswap16(version);
  // MAT 7.3 files are HDF5, read by libhdf5 through matio; fuzz_mat found an
  // ASan memcpy-param-overlap inside libhdf5 (H5HG_read, from H5Aread) on a
  // malformed one. No checked structure walk exists for HDF5 here, so they are
  // refused (every file of ../shared/data is level 5).
  if (version == 0x0200)
    throw InputError(path + ": MAT 7.3 (HDF5) files are not supported; save it as a level-5 MAT-file "
                     "(MATLAB: save(name, '-v7'))");
  Checker(path, swap).TopLevel(Buffer{b, bytes.size(), "the file"});
}

void CheckMatFileStructure(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw InputError("cannot open " + path + ": " + std::strerror(errno));
  if (st.st_size > kMaxFileBytes)
    throw InputError(path + ": MAT-file of " + std::to_string(st.st_size >> 20) + " MB; at most " +
                     std::to_string(kMaxFileBytes >> 20) + " MB are read");
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "rb"), std::fclose);
  if (!f) throw InputError("cannot open " + path + ": " + std::strerror(errno));
  std::string bytes(static_cast<size_t>(st.st_size), '\0');
  const size_t got = bytes.empty() ? 0 : std::fread(&bytes[0], 1, bytes.size(), f.get());
  if (got != bytes.size()) throw InputError("cannot read " + path + ": short read");
  CheckMatV5Structure(bytes, path);
}

}  // namespace revdmp
