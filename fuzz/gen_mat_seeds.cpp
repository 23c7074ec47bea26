// Writes small MAT-files (our own synthetic data, free to commit) as seeds for
// the 'mat' fuzz target: the LASA and robot3d layouts the loader reads, in
// MAT v5 (uncompressed and zlib-compressed), v7.3 (HDF5) and v4, with the
// variants the loader distinguishes (with/without t, dt; int/single data;
// 1..3 DOFs) and a few layouts it must refuse.
//
//   gen_mat_seeds OUTDIR
//   gen_mat_seeds --shrink IN.mat OUT.mat
//
// The first form is deterministic for MAT v4/v5 (fixed header text); its
// output is committed as fuzz/corpus/mat/. The second form makes a small
// uncompressed copy of a (real) MAT-file for a fast seed: the same variables,
// classes, fields and names, but at most kShrinkCells elements per cell and
// kShrinkColumns columns per numeric matrix. scripts/fuzz.sh applies it at run
// time to the files in $REVDMP_DATA_DIR, writing into its work directory
// outside the repository (those files must not be copied into the project).
#include <matio.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

namespace {

const char* kHeader = "MATLAB 5.0 MAT-file, revdmp fuzz seed (synthetic data)";
// Marks --shrink output, so that a fuzzer finding derived from it is recognised.
const char* kShrunkHeader =
    "MATLAB 5.0 MAT-file, revdmp fuzz seed: SHRUNK COPY OF REVDMP_DATA_DIR DATA, DO NOT COMMIT";

matvar_t* Double(const char* name, size_t rows, size_t cols, const std::vector<double>& v) {
  size_t dims[2] = {rows, cols};
  return Mat_VarCreate(name, MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, const_cast<double*>(v.data()), 0);
}

matvar_t* Single(const char* name, size_t rows, size_t cols, const std::vector<float>& v) {
  size_t dims[2] = {rows, cols};
  return Mat_VarCreate(name, MAT_C_SINGLE, MAT_T_SINGLE, 2, dims, const_cast<float*>(v.data()), 0);
}

matvar_t* Int16(const char* name, size_t rows, size_t cols, const std::vector<short>& v) {
  size_t dims[2] = {rows, cols};
  return Mat_VarCreate(name, MAT_C_INT16, MAT_T_INT16, 2, dims, const_cast<short*>(v.data()), 0);
}

matvar_t* Text(const char* name, const std::string& s) {
  size_t dims[2] = {1, s.size()};
  return Mat_VarCreate(name, MAT_C_CHAR, MAT_T_UINT8, 2, dims, const_cast<char*>(s.data()), 0);
}

matvar_t* Cell(const char* name, size_t rows, size_t cols, const std::vector<matvar_t*>& items) {
  size_t dims[2] = {rows, cols};
  matvar_t* c = Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0);
  for (size_t i = 0; i < items.size(); ++i) Mat_VarSetCell(c, static_cast<int>(i), items[i]);
  return c;
}

matvar_t* Struct(const std::vector<std::pair<const char*, matvar_t*>>& fields) {
  size_t dims[2] = {1, 1};
  std::vector<const char*> names;
  for (const auto& f : fields) names.push_back(f.first);
  matvar_t* s = Mat_VarCreateStruct(nullptr, 2, dims, names.data(), static_cast<unsigned>(names.size()));
  for (const auto& f : fields) Mat_VarSetStructFieldByName(s, f.first, 0, f.second);
  return s;
}

/// D x N column-major positions of a small arc.
std::vector<double> Arc(size_t d, size_t n, double phase) {
  std::vector<double> v(d * n);
  for (size_t k = 0; k < n; ++k)
    for (size_t j = 0; j < d; ++j)
      v[k * d + j] = std::cos(phase + 0.3 * static_cast<double>(j) + static_cast<double>(k) / n) *
                     (1.0 + static_cast<double>(j));
  return v;
}

std::vector<double> Times(size_t n, double dt) {
  std::vector<double> t(n);
  for (size_t k = 0; k < n; ++k) t[k] = static_cast<double>(k) * dt;
  return t;
}

/// A LASA demonstration struct. Optional fields by flag.
matvar_t* LasaDemo(size_t d, size_t n, double phase, bool with_t, bool with_dt, bool with_vel) {
  std::vector<std::pair<const char*, matvar_t*>> f;
  f.emplace_back("pos", Double(nullptr, d, n, Arc(d, n, phase)));
  if (with_t) f.emplace_back("t", Double(nullptr, 1, n, Times(n, 0.01)));
  if (with_vel) f.emplace_back("vel", Double(nullptr, d, n, Arc(d, n, phase + 1.0)));
  if (with_dt) f.emplace_back("dt", Double(nullptr, 1, 1, {0.01}));
  return Struct(f);
}

bool Write(const std::string& path, mat_ft version, matio_compression comp, const std::vector<matvar_t*>& vars,
           const char* header = kHeader) {
  mat_t* m = Mat_CreateVer(path.c_str(), version == MAT_FT_MAT4 ? nullptr : header, version);
  bool ok = m != nullptr;
  for (matvar_t* v : vars) {
    if (m && Mat_VarWrite(m, v, comp) != 0) ok = false;
    Mat_VarFree(v);
  }
  if (m) Mat_Close(m);
  if (!ok) std::fprintf(stderr, "gen_mat_seeds: could not write %s\n", path.c_str());
  return ok;
}

constexpr size_t kShrinkCells = 3;
constexpr size_t kShrinkColumns = 12;

/// A small copy of `v` (see the file comment); null if it cannot be copied.
matvar_t* Shrink(const matvar_t* v, const char* name) {
  if (!v || v->rank != 2 || !v->dims) return nullptr;
  size_t dims[2] = {v->dims[0], v->dims[1]};
  if (v->class_type == MAT_C_CELL) {
    const size_t n = dims[0] * dims[1];
    if (n > 0 && !v->data) return nullptr;
    const size_t keep = std::min(n, kShrinkCells);
    if (dims[0] == 1) dims[1] = keep; else { dims[0] = keep; dims[1] = keep ? 1 : 0; }
    matvar_t* c = Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0);
    for (size_t i = 0; i < keep; ++i) {
      const matvar_t* item = Mat_VarGetCell(const_cast<matvar_t*>(v), static_cast<int>(i));
      if (matvar_t* s = Shrink(item, nullptr)) Mat_VarSetCell(c, static_cast<int>(i), s);
    }
    return c;
  }
  if (v->class_type == MAT_C_STRUCT) {
    if (dims[0] * dims[1] != 1) return nullptr;
    const unsigned nf = Mat_VarGetNumberOfFields(const_cast<matvar_t*>(v));
    char* const* fields = Mat_VarGetStructFieldnames(v);
    std::vector<const char*> names(fields, fields + nf);
    matvar_t* s = Mat_VarCreateStruct(name, 2, dims, names.data(), nf);
    for (unsigned i = 0; i < nf; ++i) {
      const matvar_t* f = Mat_VarGetStructFieldByIndex(const_cast<matvar_t*>(v), i, 0);
      if (matvar_t* c = Shrink(f, nullptr)) Mat_VarSetStructFieldByIndex(s, i, 0, c);
    }
    return s;
  }
  const bool numeric = v->class_type >= MAT_C_DOUBLE && v->class_type <= MAT_C_UINT64 && !v->isComplex;
  if (numeric && v->data && dims[1] > kShrinkColumns) {
    dims[1] = kShrinkColumns;  // column-major: the first columns are a prefix
    return Mat_VarCreate(name, v->class_type, v->data_type, 2, dims, v->data, 0);
  }
  matvar_t* d = Mat_VarDuplicate(v, 1);
  if (d && name) {
    std::free(d->name);
    d->name = strdup(name);
  }
  return d;
}

int ShrinkFile(const char* in, const char* out) {
  mat_t* src = Mat_Open(in, MAT_ACC_RDONLY);
  if (!src) {
    std::fprintf(stderr, "gen_mat_seeds: cannot open %s\n", in);
    return 1;
  }
  std::vector<matvar_t*> vars;
  while (matvar_t* v = Mat_VarReadNext(src)) {
    if (matvar_t* s = Shrink(v, v->name)) vars.push_back(s);
    Mat_VarFree(v);
  }
  Mat_Close(src);
  return Write(out, MAT_FT_MAT5, MAT_COMPRESSION_NONE, vars, kShrunkHeader) ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 4 && std::string(argv[1]) == "--shrink") return ShrinkFile(argv[2], argv[3]);
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s OUTDIR | --shrink IN.mat OUT.mat\n", argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  bool ok = true;
  const auto none = MAT_COMPRESSION_NONE, zlib = MAT_COMPRESSION_ZLIB;

  // LASA layout: 3 demonstrations (index 0..2), 2 DOFs, t, vel, per-demo dt.
  auto lasa = [] {
    return std::vector<matvar_t*>{
        Double("dt", 1, 1, {0.02}),
        Cell("demos", 1, 3,
             {LasaDemo(2, 6, 0.0, true, true, true), LasaDemo(2, 5, 0.5, true, true, true),
              LasaDemo(2, 4, 1.0, true, true, true)})};
  };
  ok &= Write(dir + "/lasa_v5.mat", MAT_FT_MAT5, none, lasa());
  ok &= Write(dir + "/lasa_v5_zlib.mat", MAT_FT_MAT5, zlib, lasa());
  // LASA without t: time from the demo's dt / the file's dt / the rate.
  ok &= Write(dir + "/lasa_no_t.mat", MAT_FT_MAT5, none,
              {Double("dt", 1, 1, {0.02}),
               Cell("demos", 1, 3,
                    {LasaDemo(2, 4, 0.0, false, true, false), LasaDemo(2, 4, 0.5, false, false, true),
                     LasaDemo(1, 3, 1.0, false, true, false)})});
  ok &= Write(dir + "/lasa_no_dt.mat", MAT_FT_MAT5, none,
              {Cell("demos", 3, 1,
                    {LasaDemo(3, 4, 0.0, false, false, true), LasaDemo(2, 3, 0.5, false, false, false),
                     LasaDemo(1, 2, 1.0, false, false, false)})});
  // Other element types: int16 positions, single t.
  {
    const size_t n = 4;
    std::vector<float> t = {0.0f, 0.5f, 1.0f, 1.5f};
    matvar_t* s = Struct({{"pos", Int16(nullptr, 3, n, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, -12})},
                          {"t", Single(nullptr, 1, n, t)}});
    ok &= Write(dir + "/lasa_int16.mat", MAT_FT_MAT5, none, {Cell("demos", 1, 1, {s})});
  }

  // robot3d layout: data Kx1 cell of 6xT (and 4xT, 2xT), dt optional.
  auto robot = [](bool dt) {
    std::vector<matvar_t*> v;
    if (dt) v.push_back(Double("dt", 1, 1, {0.01}));
    v.push_back(Cell("data", 3, 1,
                     {Double(nullptr, 6, 5, Arc(6, 5, 0.0)), Double(nullptr, 4, 4, Arc(4, 4, 0.3)),
                      Double(nullptr, 2, 3, Arc(2, 3, 0.6))}));
    return v;
  };
  ok &= Write(dir + "/robot_v5.mat", MAT_FT_MAT5, none, robot(true));
  ok &= Write(dir + "/robot_v5_zlib.mat", MAT_FT_MAT5, zlib, robot(true));
  ok &= Write(dir + "/robot_no_dt.mat", MAT_FT_MAT5, none, robot(false));

  // Layouts to refuse: wrong classes, no known variable, v4 (no cells).
  ok &= Write(dir + "/wrong_classes.mat", MAT_FT_MAT5, none,
              {Text("dt", "0.01"), Cell("data", 1, 2, {Text(nullptr, "abc"), Double(nullptr, 7, 2, Arc(7, 2, 0))})});
  ok &= Write(dir + "/unknown_layout.mat", MAT_FT_MAT5, none, {Double("x", 2, 2, {1, 2, 3, 4})});
  ok &= Write(dir + "/v4.mat", MAT_FT_MAT4, none, {Double("data", 6, 3, Arc(6, 3, 0)), Double("dt", 1, 1, {0.1})});

  // MAT v7.3 (HDF5), if this matio has HDF5 support.
  ok &= Write(dir + "/lasa_v73.mat", MAT_FT_MAT73, none, lasa());
  return ok ? 0 : 1;
}
