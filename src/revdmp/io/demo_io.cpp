// Implements src/revdmp/io/demo_io.hpp: strict CSV reading, MAT-file reading (LASA
// and robot3d layouts, through matio's C API) and atomic file writing.
//
// Message conventions: CSV errors are "FILE:LINE:COLUMN: column COLUMN (`name`):
// ..." with 1-based line and column numbers; MAT errors name the file, the
// variable and, where it applies, the demonstration index (0-based, as on the
// command line), the DOF and the sample (1-based, said so).
//
// MAT time stamps (decided after inspecting the real data in REVDMP_DATA_DIR):
// in every LASA file each demonstration's `t` field is strictly increasing,
// starts at 0 and equals k*dt (that demonstration's own `dt` field) to within
// 5e-16 s; the file-level `dt` differs from every demonstration's own `dt`.
// So: a demonstration's `t` field is authoritative; a `t` that is not finite
// or not strictly increasing is an error naming the sample (it is never
// silently replaced). Only when `t` is absent are the time stamps k*dt, with
// the demonstration's own `dt`, else the file-level `dt`, else --rate.
// robot3d files have no time vector: t_k = k*dt with the file's `dt`, or
// 1/rate_hz when the file has none (the two Cshape files); a `dt` in the file
// takes precedence over a given rate, as a CSV `t` column does.
#include "revdmp/io/demo_io.hpp"

#include <fcntl.h>
#include <matio.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string_view>
#include <vector>

#include "revdmp/io/mat_check.hpp"
#include "revdmp/error.hpp"

namespace revdmp {
namespace {

// ----------------------------------------------------------------- limits ---
constexpr long kMaxSamples = 10'000'000;    // data rows / time stamps
constexpr long kMaxColumns = 1000;          // CSV columns, including `t`
constexpr long kMaxValues = 25'000'000;     // samples x columns (200 MB of doubles); see README, Limits
constexpr size_t kMaxLineBytes = 1u << 20;  // one CSV line

// ---------------------------------------------------------------- helpers ---
std::string Num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

/// A field or name quoted for a message: printable ASCII kept, every other
/// byte as \xNN, at most `max` bytes shown.
std::string Quote(std::string_view s, size_t max = 40) {
  std::string out = "`";
  const size_t n = std::min(s.size(), max);
  for (size_t i = 0; i < n; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02X", c);
      out += buf;
    }
  }
  out += '`';
  if (s.size() > max) out += "... (" + std::to_string(s.size()) + " bytes)";
  return out;
}

std::string_view Trim(std::string_view s) {
  size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t')) --e;
  return s.substr(b, e - b);
}

bool IsBlank(std::string_view s) { return Trim(s).empty(); }
bool IsComment(std::string_view s) {
  const std::string_view t = Trim(s);
  return !t.empty() && t[0] == '#';
}

std::vector<std::string_view> SplitCommas(std::string_view line) {
  std::vector<std::string_view> out;
  size_t start = 0;
  while (true) {
    const size_t c = line.find(',', start);
    if (c == std::string_view::npos) {
      out.push_back(line.substr(start));
      return out;
    }
    out.push_back(line.substr(start, c - start));
    start = c + 1;
  }
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string Extension(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  const size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  return Lower(path.substr(dot));
}

std::string IndexOutOfRange(int index, const std::string& path, long count) {
  return "demonstration index " + std::to_string(index) + " out of range for " + path +
         " (it holds " + std::to_string(count) + ": valid 0.." + std::to_string(count - 1) + ")";
}

/// Sampling period from --rate, for files without time stamps.
double PeriodFromRate(const DemoLoadOptions& options, const std::string& missing_what) {
  if (!(options.rate_hz > 0.0)) {
    throw InputError(missing_what + " and no rate given (use --rate HZ)");
  }
  if (!std::isfinite(options.rate_hz) || !std::isfinite(1.0 / options.rate_hz) ||
      1.0 / options.rate_hz <= 0.0) {
    throw InputError(missing_what + "; the given rate " + Num(options.rate_hz) +
                     " Hz is not a usable sampling rate");
  }
  return 1.0 / options.rate_hz;
}

// -------------------------------------------------------------------- CSV ---

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

/// Reads a file line by line through a fixed buffer; strips "\n" and a "\r"
/// before it; refuses lines longer than kMaxLineBytes.
class LineReader {
 public:
  LineReader(std::FILE* f, const std::string& path) : f_(f), path_(path) {}

  /// Next line into `line`; false at the end of the file.
  bool Next(std::string& line) {
    line.clear();
    bool got = false;
    while (true) {
      if (pos_ == len_) {
        if (eof_) break;
        len_ = std::fread(buf_, 1, sizeof buf_, f_);
        pos_ = 0;
        if (len_ == 0) {
          if (std::ferror(f_)) {
            throw InputError("cannot read " + path_ + ": " + std::strerror(errno ? errno : EIO));
          }
          eof_ = true;
          break;
        }
      }
      got = true;
      const char* start = buf_ + pos_;
      const void* nl = std::memchr(start, '\n', len_ - pos_);
      const size_t take =
          nl ? static_cast<size_t>(static_cast<const char*>(nl) - start) : len_ - pos_;
      if (line.size() + take > kMaxLineBytes) {
        throw InputError(path_ + ":" + std::to_string(number_ + 1) + ": line longer than " +
                         std::to_string(kMaxLineBytes) + " bytes (not a demonstration CSV?)");
      }
      line.append(start, take);
      pos_ += take;
      if (nl) {
        ++pos_;  // the '\n'
        break;
      }
    }
    if (!got) return false;
    ++number_;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    return true;
  }

  long number() const { return number_; }  // 1-based number of the last line read

 private:
  std::FILE* f_;
  const std::string& path_;
  char buf_[1 << 16];
  size_t pos_ = 0, len_ = 0;
  bool eof_ = false;
  long number_ = 0;
};

}  // namespace

Demonstration LoadCsv(const std::string& path, const DemoLoadOptions& options) {
  if (options.index != 0) throw InputError(IndexOutOfRange(options.index, path, 1));
  errno = 0;
  FilePtr file(std::fopen(path.c_str(), "rb"));
  if (!file) throw InputError("cannot open " + path + ": " + std::strerror(errno));
  auto reader = std::make_unique<LineReader>(file.get(), path);
  std::string line;

  // Header: the first line that is neither blank nor a comment.
  long header_line = 0;
  while (reader->Next(line)) {
    if (reader->number() == 1 && line.compare(0, 3, "\xEF\xBB\xBF") == 0) line.erase(0, 3);  // BOM
    if (IsBlank(line) || IsComment(line)) continue;
    header_line = reader->number();
    break;
  }
  if (header_line == 0) throw InputError(path + ": empty file (no header row)");

  std::vector<std::string> names;
  {
    const auto fields = SplitCommas(line);
    if (static_cast<long>(fields.size()) > kMaxColumns) {
      throw InputError(path + ":" + std::to_string(header_line) + ": " +
                       std::to_string(fields.size()) + " columns; at most " +
                       std::to_string(kMaxColumns) + " are supported");
    }
    for (size_t c = 0; c < fields.size(); ++c) {
      std::string_view name = Trim(fields[c]);
      if (name.size() >= 2 && name.front() == '"' && name.back() == '"') {
        name = Trim(name.substr(1, name.size() - 2));
      }
      const std::string where = path + ":" + std::to_string(header_line) + ":" +
                                std::to_string(c + 1) + ": column " + std::to_string(c + 1);
      if (name.empty()) throw InputError(where + ": empty column name in the header");
      for (unsigned char ch : name) {
        if (ch < 0x20 || ch == 0x7f || ch == '"') {
          throw InputError(where + ": column name " + Quote(name) +
                           " contains a control character or a quote");
        }
      }
      for (size_t p = 0; p < names.size(); ++p) {
        if (names[p] == name) {
          throw InputError(where + ": duplicate column name " + Quote(name) + " (also column " +
                           std::to_string(p + 1) + ")");
        }
      }
      names.emplace_back(name);
    }
  }
  const long columns = static_cast<long>(names.size());
  long time_col = -1;
  for (long c = 0; c < columns; ++c) {
    if (names[c] == "t" || names[c] == "time") {
      if (time_col >= 0) {
        throw InputError(path + ":" + std::to_string(header_line) + ":" + std::to_string(c + 1) +
                         ": two time columns: " + Quote(names[time_col]) + " (column " +
                         std::to_string(time_col + 1) + ") and " + Quote(names[c]) + " (column " +
                         std::to_string(c + 1) + ")");
      }
      time_col = c;
    }
  }
  const long dofs = columns - (time_col >= 0 ? 1 : 0);
  if (dofs < 1) {
    throw InputError(path + ":" + std::to_string(header_line) +
                     ": no DOF column (the header holds only the time column " +
                     Quote(names[time_col]) + ")");
  }
  double period = 0.0;
  if (time_col < 0) {
    period = PeriodFromRate(options, "no time column `t` in " + path);
  }

  // Data rows, stored row-major: t (if any) then the DOFs in header order.
  std::vector<double> values;
  long rows = 0;
  long first_blank = 0;  // a blank line seen after the header (0 = none yet)
  double prev_t = 0.0;
  long prev_t_line = 0;
  std::string field;
  while (reader->Next(line)) {
    const long ln = reader->number();
    if (IsComment(line)) continue;
    if (IsBlank(line)) {
      if (first_blank == 0) first_blank = ln;
      continue;
    }
    if (first_blank != 0) {
      throw InputError(path + ":" + std::to_string(first_blank) +
                       ": blank line inside the data (data follows at line " + std::to_string(ln) +
                       "); blank lines are allowed only at the end");
    }
    const auto fields = SplitCommas(line);
    if (static_cast<long>(fields.size()) != columns) {
      throw InputError(path + ":" + std::to_string(ln) + ": row has " +
                       std::to_string(fields.size()) + " fields but the header (line " +
                       std::to_string(header_line) + ") has " + std::to_string(columns) +
                       " columns");
    }
    if (rows >= kMaxSamples) {
      throw InputError(path + ":" + std::to_string(ln) + ": more than " +
                       std::to_string(kMaxSamples) + " samples; refusing to load the file");
    }
    if ((rows + 1) * columns > kMaxValues) {
      throw InputError(path + ":" + std::to_string(ln) + ": more than " +
                       std::to_string(kMaxValues) + " values (samples x " + std::to_string(columns) +
                       " columns), the limit that bounds memory (200 MB of doubles); refusing to load "
                       "the file (downsample the recording or split its DOFs)");
    }
    for (long c = 0; c < columns; ++c) {
      // "FILE:LINE:COLUMN: column COLUMN (`name`)", built only for a message.
      auto where = [&] {
        return path + ":" + std::to_string(ln) + ":" + std::to_string(c + 1) + ": column " +
               std::to_string(c + 1) + " (" + Quote(names[c]) + ")";
      };
      const std::string_view f = Trim(fields[c]);
      if (f.empty()) throw InputError(where() + ": empty value");
      field.assign(f.data(), f.size());  // NUL-terminated copy for strtod
      char* end = nullptr;
      errno = 0;
      const double v = std::strtod(field.c_str(), &end);
      const int parse_errno = errno;
      if (end != field.c_str() + field.size()) {
        throw InputError(where() + ": not a number: " + Quote(f));
      }
      if (std::isnan(v)) throw InputError(where() + ": NaN is not allowed: " + Quote(f));
      if (!std::isfinite(v)) {
        throw InputError(where() +
                         (parse_errno == ERANGE ? ": value out of range: " : ": infinite value: ") +
                         Quote(f));
      }
      if (c == time_col) {
        if (rows > 0 && !(v > prev_t)) {
          throw InputError(where() + ": time " + Num(v) + " is not greater than " + Num(prev_t) +
                           " at line " + std::to_string(prev_t_line) +
                           " (time must be strictly increasing)");
        }
        prev_t = v;
        prev_t_line = ln;
      }
      values.push_back(v);
    }
    ++rows;
  }
  if (rows == 0) {
    throw InputError(path + ": no data rows after the header (line " + std::to_string(header_line) +
                     ")");
  }

  Demonstration demo;
  demo.source = path;
  demo.t.resize(rows);
  demo.y.resize(rows, dofs);
  for (long c = 0; c < columns; ++c) {
    if (c != time_col) demo.dof_names.push_back(names[c]);
  }
  for (long r = 0; r < rows; ++r) {
    const double* row = values.data() + r * columns;
    long j = 0;
    for (long c = 0; c < columns; ++c) {
      if (c == time_col) {
        demo.t(r) = row[c];
      } else {
        demo.y(r, j++) = row[c];
      }
    }
    if (time_col < 0) demo.t(r) = static_cast<double>(r) * period;
  }
  ValidateDemonstration(demo, 2);
  return demo;
}

// -------------------------------------------------------------------- MAT ---
namespace {

// matio reports problems through a log function; by default it prints
// nothing. We collect its messages (per thread) to append them to ours.
thread_local std::string g_matio_log;
// Size of the MAT-file being read (set by OpenMat), to bound declared sizes.
thread_local long long g_mat_file_size = 0;

void CaptureMatioLog(int /*level*/, char* message) {
  if (!message || g_matio_log.size() > 2000) return;
  if (!g_matio_log.empty()) g_matio_log += "; ";
  g_matio_log += message;
  while (!g_matio_log.empty() && (g_matio_log.back() == '\n' || g_matio_log.back() == ' ')) {
    g_matio_log.pop_back();
  }
}

void InstallMatioLog() {
  static std::once_flag once;
  std::call_once(once, [] { Mat_LogInitFunc("revdmp", &CaptureMatioLog); });
}

std::string MatioDetail() {
  return g_matio_log.empty() ? std::string() : " (matio: " + g_matio_log + ")";
}

struct MatCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatPtr = std::unique_ptr<mat_t, MatCloser>;
using VarPtr = std::unique_ptr<matvar_t, VarFreer>;  // top-level variables only

MatPtr OpenMat(const std::string& path) {
  InstallMatioLog();
  g_matio_log.clear();
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    throw InputError("cannot open " + path + ": " + std::strerror(errno));
  }
  if (!S_ISREG(st.st_mode)) throw InputError("cannot open " + path + ": not a regular file");
  g_mat_file_size = static_cast<long long>(st.st_size);
  {
    // Only level-5 / 7.3 files (128-byte header ending in "IM" or "MI"):
    // matio reads anything else as MATLAB v4, which holds no cell arrays (so
    // never a LASA / robot3d layout), and its v4 reader trusts the header's
    // sizes (a 200-byte file made it allocate and fill 2 GB; found by fuzzing).
    FilePtr f(std::fopen(path.c_str(), "rb"));
    if (!f) throw InputError("cannot open " + path + ": " + std::strerror(errno));
    unsigned char header[128];
    const size_t got = std::fread(header, 1, sizeof header, f.get());
    if (got != sizeof header || !((header[126] == 'I' && header[127] == 'M') ||
                                  (header[126] == 'M' && header[127] == 'I'))) {
      throw InputError("cannot open " + path + " as a MAT-file: no MATLAB level-5 / 7.3 header" +
                       std::string(got == sizeof header ? "" : " (file shorter than 128 bytes)") +
                       " (MATLAB v4 files are not supported)");
    }
  }
  // Every data element well formed before matio sees the file (mat_check.hpp):
  // matio 1.5.23 returns a matrix whose data element has an unknown type
  // unread (uninitialised memory as positions; tests/fuzz_regressions/mat/unknown_data_type_unread_by_matio.mat).
  CheckMatFileStructure(path);
  MatPtr mat(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  if (!mat) {
    throw InputError("cannot open " + path + " as a MAT-file (unreadable, or not a MATLAB " +
                     "level-5 / 7.3 MAT-file)" + MatioDetail());
  }
  return mat;
}

/// Variable names in the file, for messages ("a, b, c" or "none").
std::string VariableNames(mat_t* mat) {
  Mat_Rewind(mat);
  std::string names;
  int count = 0;
  while (matvar_t* v = Mat_VarReadNextInfo(mat)) {
    VarPtr guard(v);
    if (++count > 20) {
      names += ", ...";
      break;
    }
    if (!names.empty()) names += ", ";
    names += v->name ? Quote(v->name) : std::string("(unnamed)");
  }
  Mat_Rewind(mat);
  return names.empty() ? std::string("none") : names;
}

bool HasVariable(mat_t* mat, const char* name) {
  VarPtr info(Mat_VarReadInfo(mat, name));
  return static_cast<bool>(info);
}

/// Variable `name` with its data, or null if the file has no such variable;
/// throws if it is there but cannot be read.
VarPtr ReadOptional(mat_t* mat, const char* name, const std::string& path) {
  g_matio_log.clear();
  VarPtr v(Mat_VarRead(mat, name));
  if (!v && HasVariable(mat, name)) {
    throw InputError(path + ": cannot read variable `" + name + "`" + MatioDetail());
  }
  return v;
}

const char* ClassName(matio_classes c) {
  switch (c) {
    case MAT_C_CELL:
      return "cell array";
    case MAT_C_STRUCT:
      return "struct";
    case MAT_C_OBJECT:
      return "object";
    case MAT_C_CHAR:
      return "char array";
    case MAT_C_SPARSE:
      return "sparse matrix";
    case MAT_C_DOUBLE:
      return "double matrix";
    case MAT_C_SINGLE:
      return "single matrix";
    case MAT_C_INT8:
      return "int8 matrix";
    case MAT_C_UINT8:
      return "uint8 matrix";
    case MAT_C_INT16:
      return "int16 matrix";
    case MAT_C_UINT16:
      return "uint16 matrix";
    case MAT_C_INT32:
      return "int32 matrix";
    case MAT_C_UINT32:
      return "uint32 matrix";
    case MAT_C_INT64:
      return "int64 matrix";
    case MAT_C_UINT64:
      return "uint64 matrix";
    case MAT_C_FUNCTION:
      return "function handle";
    default:
      return "value of unknown class";
  }
}

/// Number of elements, or -1 if the dimensions are not a valid 2-D shape.
long Numel2(const matvar_t* v) {
  if (!v || v->rank != 2 || !v->dims) return -1;
  const size_t r = v->dims[0], c = v->dims[1];
  if (r > static_cast<size_t>(kMaxValues) || c > static_cast<size_t>(kMaxValues)) return -1;
  if (r != 0 && c > static_cast<size_t>(kMaxValues) / r) return -1;
  return static_cast<long>(r * c);
}

std::string Shape(const matvar_t* v) {
  if (!v || !v->dims || v->rank < 1) return "?";
  std::string s;
  for (int i = 0; i < v->rank && i < 8; ++i) {
    if (i) s += "x";
    s += std::to_string(v->dims[i]);
  }
  return s;
}

/// The real numeric 2-D matrix `v` as doubles; throws naming `what`.
Eigen::MatrixXd NumericMatrix(const matvar_t* v, const std::string& what) {
  if (!v) throw InputError(what + " is missing");
  switch (v->class_type) {
    case MAT_C_DOUBLE:
    case MAT_C_SINGLE:
    case MAT_C_INT8:
    case MAT_C_UINT8:
    case MAT_C_INT16:
    case MAT_C_UINT16:
    case MAT_C_INT32:
    case MAT_C_UINT32:
    case MAT_C_INT64:
    case MAT_C_UINT64:
      break;
    default:
      throw InputError(what + " is a " + ClassName(v->class_type) +
                       "; expected a real numeric matrix");
  }
  if (v->isComplex) throw InputError(what + " is complex; expected a real matrix");
  const long n = Numel2(v);
  if (n < 0) throw InputError(what + " has dimensions " + Shape(v) + "; expected a 2-D matrix");
  const size_t esize = Mat_SizeOf(v->data_type);
  if (n > 0 &&
      (!v->data || esize == 0 || v->data_size <= 0 || static_cast<size_t>(v->data_size) != esize ||
       v->nbytes < static_cast<size_t>(n) * esize)) {
    throw InputError(what + ": the data could not be read (corrupt or truncated file?)" +
                     MatioDetail());
  }
  // matio 1.5.23 allocates a matrix's declared size and does not always report
  // data missing from the file (the rest is whatever malloc returned: found
  // by fuzzing, a 1.5 KB file "held" 3 x 5064961 zeros). A matrix cannot hold
  // more than the file does (x1032, zlib's largest expansion, if compressed).
  const double file_bytes = static_cast<double>(g_mat_file_size) *
                            (v->compression == MAT_COMPRESSION_ZLIB ? 1032.0 : 1.0);
  if (static_cast<double>(n) * static_cast<double>(esize) > file_bytes) {
    throw InputError(what + " is " + Shape(v) + ", more data than the file holds (corrupt or " +
                     "truncated file?)" + MatioDetail());
  }
  const long rows = static_cast<long>(v->dims[0]), cols = static_cast<long>(v->dims[1]);
  Eigen::MatrixXd m(rows, cols);  // column-major, like MATLAB
  auto copy = [&](auto tag) {
    using T = decltype(tag);
    const T* p = static_cast<const T*>(v->data);
    for (long i = 0; i < n; ++i) m.data()[i] = static_cast<double>(p[i]);
  };
  switch (v->data_type) {
    case MAT_T_DOUBLE:
      copy(double{});
      break;
    case MAT_T_SINGLE:
      copy(float{});
      break;
    case MAT_T_INT8:
      copy(mat_int8_t{});
      break;
    case MAT_T_UINT8:
      copy(mat_uint8_t{});
      break;
    case MAT_T_INT16:
      copy(mat_int16_t{});
      break;
    case MAT_T_UINT16:
      copy(mat_uint16_t{});
      break;
    case MAT_T_INT32:
      copy(mat_int32_t{});
      break;
    case MAT_T_UINT32:
      copy(mat_uint32_t{});
      break;
    case MAT_T_INT64:
      copy(mat_int64_t{});
      break;
    case MAT_T_UINT64:
      copy(mat_uint64_t{});
      break;
    default:
      if (n > 0)
        throw InputError(what + ": unsupported element type " + std::to_string(v->data_type));
  }
  return m;
}

/// A finite positive scalar (a sampling period).
double PositiveScalar(const matvar_t* v, const std::string& what) {
  const Eigen::MatrixXd m = NumericMatrix(v, what);
  if (m.size() != 1) throw InputError(what + " is " + Shape(v) + "; expected a scalar");
  const double x = m(0, 0);
  if (!std::isfinite(x) || !(x > 0.0)) {
    throw InputError(what + " is " + Num(x) + "; expected a finite positive sampling period");
  }
  return x;
}

const char* kDofNames[] = {"x", "y", "z"};

/// Checks that every entry of the D x N matrix `m` (rows = DOFs) is finite.
void CheckFinite(const Eigen::MatrixXd& m, const std::string& what) {
  for (long k = 0; k < m.cols(); ++k) {
    for (long j = 0; j < m.rows(); ++j) {
      if (!std::isfinite(m(j, k))) {
        throw InputError(what + ": row " + std::to_string(j + 1) + " (DOF " +
                         (j < 3 ? std::string(kDofNames[j]) : std::to_string(j + 1)) +
                         "), sample " + std::to_string(k + 1) + " (1-based) is " + Num(m(j, k)));
      }
    }
  }
}

/// The cell array `var` (a vector) and its number of elements.
long CellCount(const matvar_t* var, const std::string& what) {
  if (var->class_type != MAT_C_CELL) {
    throw InputError(what + " is a " + ClassName(var->class_type) + "; expected a cell array");
  }
  const long n = Numel2(var);
  if (n < 0 || (var->dims[0] != 1 && var->dims[1] != 1)) {
    throw InputError(what + " is a " + Shape(var) + " cell array; expected a 1xK or Kx1 cell");
  }
  return n;
}

matvar_t* CellAt(matvar_t* var, int index, const std::string& what) {
  if (!var->data) throw InputError(what + ": the cells could not be read" + MatioDetail());
  matvar_t* c = Mat_VarGetCell(var, index);
  if (!c)
    throw InputError(what + ": cell at index " + std::to_string(index) + " is empty or unreadable");
  return c;
}

/// False if matio returned a struct whose field table is missing or shorter
/// than its field count (matio 1.5.23 does after some read errors, and
/// Mat_VarGetStructFieldByName then dereferences a null pointer).
bool StructReadable(matvar_t* s) {
  const unsigned nf = Mat_VarGetNumberOfFields(s);
  if (nf == 0) return true;
  char* const* names = Mat_VarGetStructFieldnames(s);
  if (!names || !s->data || s->nbytes / sizeof(matvar_t*) < nf) return false;
  for (unsigned i = 0; i < nf; ++i)
    if (!names[i]) return false;
  return true;
}

Demonstration MakeDemo(const std::string& path, int index, const Eigen::MatrixXd& pos,
                       const Eigen::MatrixXd* vel, Eigen::VectorXd t) {
  Demonstration demo;
  demo.source = path + "#" + std::to_string(index);
  for (long j = 0; j < pos.rows(); ++j) demo.dof_names.push_back(kDofNames[j]);
  demo.t = std::move(t);
  demo.y = pos.transpose();
  if (vel) demo.yd = vel->transpose();
  ValidateDemonstration(demo, 2);
  return demo;
}

Eigen::VectorXd UniformTime(long n, double dt) {
  Eigen::VectorXd t(n);
  for (long k = 0; k < n; ++k) t(k) = static_cast<double>(k) * dt;
  return t;
}

/// LASA layout: `demos` 1xK cell of 1x1 structs {pos DxN, t 1xN, vel DxN, dt}.
Demonstration LoadLasa(mat_t* mat, const VarPtr& demos, const std::string& path,
                       const DemoLoadOptions& options) {
  const std::string var = path + ": variable `demos`";
  const long count = CellCount(demos.get(), var);
  if (options.index < 0 || options.index >= count) {
    throw InputError(IndexOutOfRange(options.index, path, count));
  }
  const std::string what = var + ", demonstration index " + std::to_string(options.index);
  matvar_t* cell = CellAt(demos.get(), options.index, var);
  if (cell->class_type != MAT_C_STRUCT || Numel2(cell) != 1) {
    throw InputError(what + " is a " + Shape(cell) + " " + ClassName(cell->class_type) +
                     "; expected a 1x1 struct with fields pos, t, vel");
  }
  if (!StructReadable(cell)) {
    throw InputError(what + ": the struct could not be read (corrupt or truncated file?)" + MatioDetail());
  }
  auto field = [&](const char* name) { return Mat_VarGetStructFieldByName(cell, name, 0); };

  matvar_t* pos_var = field("pos");
  if (!pos_var) throw InputError(what + " has no field `pos`");
  const Eigen::MatrixXd pos = NumericMatrix(pos_var, what + ", field `pos`");
  if (pos.rows() < 1 || pos.rows() > 3 || pos.cols() < 2) {
    throw InputError(what + ", field `pos` is " + Shape(pos_var) +
                     "; expected D x N with D = 1..3 DOF rows and N >= 2 samples");
  }
  const long n = pos.cols();
  if (n > kMaxSamples)
    throw InputError(what + ": more than " + std::to_string(kMaxSamples) + " samples");
  CheckFinite(pos, what + ", field `pos`");

  Eigen::VectorXd t;
  if (matvar_t* t_var = field("t")) {
    const std::string tw = what + ", field `t`";
    const Eigen::MatrixXd tm = NumericMatrix(t_var, tw);
    if ((tm.rows() != 1 && tm.cols() != 1) || tm.size() != n) {
      throw InputError(tw + " is " + Shape(t_var) + "; expected a vector of " + std::to_string(n) +
                       " time stamps (one per column of `pos`)");
    }
    t = Eigen::Map<const Eigen::VectorXd>(tm.data(), n);
    for (long k = 0; k < n; ++k) {
      if (!std::isfinite(t(k))) {
        throw InputError(tw + ": sample " + std::to_string(k + 1) + " (1-based) is " + Num(t(k)));
      }
      if (k > 0 && !(t(k) > t(k - 1))) {
        throw InputError(tw + " is not strictly increasing: sample " + std::to_string(k + 1) +
                         " (1-based) is " + Num(t(k)) + " after " + Num(t(k - 1)) + " at sample " +
                         std::to_string(k));
      }
    }
  } else {
    double dt = 0.0;
    if (matvar_t* dt_var = field("dt")) {
      dt = PositiveScalar(dt_var, what + ", field `dt`");
    } else if (VarPtr dt_top = ReadOptional(mat, "dt", path)) {
      dt = PositiveScalar(dt_top.get(), path + ": variable `dt`");
    } else {
      dt = PeriodFromRate(options, what + " has no field `t`, and " + path + " has no `dt`");
    }
    t = UniformTime(n, dt);
  }

  Eigen::MatrixXd vel;
  const Eigen::MatrixXd* vel_ptr = nullptr;
  if (matvar_t* vel_var = field("vel")) {
    const std::string vw = what + ", field `vel`";
    vel = NumericMatrix(vel_var, vw);
    if (vel.rows() != pos.rows() || vel.cols() != n) {
      throw InputError(vw + " is " + Shape(vel_var) + "; expected " + std::to_string(pos.rows()) +
                       "x" + std::to_string(n) + " like `pos`");
    }
    CheckFinite(vel, vw);
    vel_ptr = &vel;
  }
  return MakeDemo(path, options.index, pos, vel_ptr, std::move(t));
}

/// robot3d layout: `data` Kx1 cell of (2D)xT matrices (rows 1..D position,
/// D+1..2D velocity); `dt` optional.
Demonstration LoadRobot3d(mat_t* mat, const VarPtr& data, const std::string& path,
                          const DemoLoadOptions& options) {
  const std::string var = path + ": variable `data`";
  const long count = CellCount(data.get(), var);
  if (options.index < 0 || options.index >= count) {
    throw InputError(IndexOutOfRange(options.index, path, count));
  }
  double dt = 0.0;
  if (VarPtr dt_var = ReadOptional(mat, "dt", path)) {
    dt = PositiveScalar(dt_var.get(), path + ": variable `dt`");
  } else {
    dt = PeriodFromRate(options, path + " has no `dt` (sampling period)");
  }
  const std::string what = var + ", demonstration index " + std::to_string(options.index);
  matvar_t* cell = CellAt(data.get(), options.index, var);
  const Eigen::MatrixXd m = NumericMatrix(cell, what);
  if (m.rows() != 2 && m.rows() != 4 && m.rows() != 6) {
    throw InputError(what + " is " + Shape(cell) +
                     "; expected 6xT (rows 1-3 position, rows 4-6 velocity)");
  }
  if (m.cols() < 2)
    throw InputError(what + " has " + std::to_string(m.cols()) + " samples; need at least 2");
  if (m.cols() > kMaxSamples)
    throw InputError(what + ": more than " + std::to_string(kMaxSamples) + " samples");
  const long d = m.rows() / 2;
  const Eigen::MatrixXd pos = m.topRows(d);
  const Eigen::MatrixXd vel = m.bottomRows(d);
  CheckFinite(pos, what + " (position rows)");
  CheckFinite(vel, what + " (velocity rows)");
  return MakeDemo(path, options.index, pos, &vel, UniformTime(m.cols(), dt));
}

[[noreturn]] void ThrowUnknownLayout(mat_t* mat, const std::string& path) {
  throw InputError(path + " holds neither `demos` (LASA layout) nor `data` (robot3d layout); " +
                   "variables found: " + VariableNames(mat));
}

}  // namespace

Demonstration LoadMat(const std::string& path, const DemoLoadOptions& options) {
  MatPtr mat = OpenMat(path);
  if (VarPtr demos = ReadOptional(mat.get(), "demos", path)) {
    return LoadLasa(mat.get(), demos, path, options);
  }
  if (VarPtr data = ReadOptional(mat.get(), "data", path)) {
    return LoadRobot3d(mat.get(), data, path, options);
  }
  ThrowUnknownLayout(mat.get(), path);
}

int CountDemonstrations(const std::string& path) {
  const std::string ext = Extension(path);
  if (ext == ".csv") return 1;
  if (ext != ".mat") {
    throw InputError(path + ": unknown file type " + Quote(ext) + " (expected .csv or .mat)");
  }
  MatPtr mat = OpenMat(path);
  for (const char* name : {"demos", "data"}) {
    VarPtr info(Mat_VarReadInfo(mat.get(), name));
    if (info) return static_cast<int>(CellCount(info.get(), path + ": variable `" + name + "`"));
  }
  ThrowUnknownLayout(mat.get(), path);
}

Demonstration LoadDemonstration(const std::string& path, const DemoLoadOptions& options) {
  const std::string ext = Extension(path);
  if (ext == ".csv") return LoadCsv(path, options);
  if (ext == ".mat") return LoadMat(path, options);
  throw InputError(path + ": unknown file type " + Quote(ext.empty() ? "(none)" : ext) +
                   " (expected .csv or .mat)");
}

// ---------------------------------------------------------------- writing ---

void WriteTrajectoryCsv(const std::string& path, const std::vector<std::string>& dof_names,
                        const Eigen::VectorXd& t, const Eigen::MatrixXd& y) {
  if (y.rows() != t.size() || static_cast<long>(dof_names.size()) != y.cols()) {
    throw std::invalid_argument("WriteTrajectoryCsv: " + std::to_string(t.size()) +
                                " time stamps, " + std::to_string(y.rows()) + " x " +
                                std::to_string(y.cols()) + " values, " +
                                std::to_string(dof_names.size()) + " names");
  }
  std::string out;
  out.reserve(static_cast<size_t>(t.size()) * static_cast<size_t>(y.cols() + 1) * 24 + 64);
  out += "t";
  for (size_t j = 0; j < dof_names.size(); ++j) {
    const std::string& name = dof_names[j];
    bool ok = !name.empty() && name != "t" && name != "time" && name.front() != '#' &&
              name.front() != ' ' && name.back() != ' ' && name.front() != '\t' &&
              name.back() != '\t';
    for (unsigned char ch : name) ok = ok && ch >= 0x20 && ch != 0x7f && ch != ',' && ch != '"';
    for (size_t p = 0; p < j; ++p) ok = ok && dof_names[p] != name;
    if (!ok) {
      throw InputError("cannot write " + path + ": DOF name " + Quote(name) +
                       " cannot be a CSV column name (empty, duplicate, `t`/`time`, " +
                       "or holds a comma, quote, control character or edge blank)");
    }
    out += ',';
    out += name;
  }
  out += '\n';
  char buf[64];
  auto put = [&](double v, long k, long j) {  // j = -1: the time column
    if (!std::isfinite(v)) {
      const std::string what = j < 0 ? std::string("time") : "DOF `" + dof_names[j] + "`";
      throw InputError("cannot write " + path + ": " + what + " at sample " +
                       std::to_string(k + 1) + " (1-based) is " + Num(v) + " (not finite)");
    }
    const auto res = std::to_chars(buf, buf + sizeof buf, v);  // shortest round-trip form
    out.append(buf, res.ptr);
  };
  for (long k = 0; k < t.size(); ++k) {
    put(t(k), k, -1);
    for (long j = 0; j < y.cols(); ++j) {
      out += ',';
      put(y(k, j), k, j);
    }
    out += '\n';
  }
  WriteFileAtomically(path, out);
}

namespace {
// Fault injection for the tests (see demo_io.hpp): REVDMP_FAULT_ENOSPC_AFTER=N
// lets the first N atomic writes of the process succeed and fails every later
// one as a full disk would (write() -> ENOSPC).
bool InjectedDiskFull() {
  static const long long limit = [] {
    const char* v = std::getenv("REVDMP_FAULT_ENOSPC_AFTER");
    return v && *v ? std::strtoll(v, nullptr, 10) : -1LL;
  }();
  if (limit < 0) return false;
  static std::atomic<long long> writes{0};
  return writes.fetch_add(1) >= limit;
}
}  // namespace

void WriteFileAtomically(const std::string& path, const std::string& contents) {
  const size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos
                              ? std::string(".")
                              : (slash == 0 ? std::string("/") : path.substr(0, slash));
  const std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
  if (base.empty() || base == "." || base == "..") {
    throw InputError("cannot write " + path + ": not a file name");
  }
  static std::atomic<unsigned long> counter{0};
  const std::string tmp = (slash == std::string::npos ? std::string() : path.substr(0, slash + 1)) +
                          "." + base + ".tmp." + std::to_string(::getpid()) + "." +
                          std::to_string(counter.fetch_add(1));

  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) {
    const int err = errno;
    throw InputError("cannot write " + path + ": cannot create a temporary file in " + dir + ": " +
                     std::strerror(err));
  }
  // From here on every failure closes (if still open) and removes the temporary.
  bool fd_open = true;
  auto fail = [&](const std::string& step, int err) {
    if (fd_open) ::close(fd);
    ::unlink(tmp.c_str());
    throw InputError("cannot write " + path + ": " + step + ": " + std::strerror(err));
  };
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode)) {
    (void)::fchmod(fd, st.st_mode & 07777);  // keep an existing file's permissions
  }
  if (InjectedDiskFull()) fail("write failed", ENOSPC);
  const char* p = contents.data();
  size_t left = contents.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("write failed", errno);
    }
    if (n == 0) fail("write failed", ENOSPC);
    p += n;
    left -= static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) fail("fsync failed", errno);
  fd_open = false;
  if (::close(fd) != 0) fail("close failed", errno);
  if (::rename(tmp.c_str(), path.c_str()) != 0) fail("rename failed", errno);
  // Make the rename itself durable (best effort: not every file system allows it).
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    (void)::fsync(dfd);
    ::close(dfd);
  }
}

}  // namespace revdmp
