#include "pipeline/h5.h"

#include <unistd.h>

#include <cstring>
#include <fstream>

namespace zsnav::pipeline {

namespace {

// HDF5 prints its error stack by default; we report through Status instead.
// The error stack is per thread in thread-safe builds (Debian's): silence
// it once on every thread that opens a file.
void SilenceHdf5() {
  thread_local bool done = false;
  if (!done) H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr), done = true;
}

// RAII for any hid_t with its close function.
struct Hid {
  hid_t id;
  herr_t (*close)(hid_t);
  ~Hid() {
    if (id >= 0) close(id);
  }
};

const char* ClassName(H5T_class_t c) {
  switch (c) {
    case H5T_INTEGER:
      return "integer";
    case H5T_FLOAT:
      return "float";
    case H5T_STRING:
      return "string";
    case H5T_COMPOUND:
      return "compound";
    default:
      return "other";
  }
}

std::string TypeString(hid_t t) {
  H5T_class_t c = H5Tget_class(t);
  size_t sz = H5Tget_size(t);
  if (c == H5T_INTEGER) return std::string(H5Tget_sign(t) == H5T_SGN_NONE ? "uint" : "int") + std::to_string(sz * 8);
  if (c == H5T_FLOAT) return "float" + std::to_string(sz * 8);
  return ClassName(c);
}

bool SameKind(hid_t a, hid_t b) {
  // A half-precision file type reads as float32 (HDF5 converts).
  if (H5Tget_class(a) == H5T_FLOAT && H5Tget_class(b) == H5T_FLOAT && H5Tget_size(a) == 2 && H5Tget_size(b) == 4)
    return true;
  return H5Tget_class(a) == H5Tget_class(b) && H5Tget_size(a) == H5Tget_size(b) &&
         (H5Tget_class(a) != H5T_INTEGER || H5Tget_sign(a) == H5Tget_sign(b));
}

}  // namespace

std::string DimsString(const Dims& d) {
  std::string s = "(";
  for (size_t i = 0; i < d.size(); ++i) s += (i ? "," : "") + std::to_string(d[i]);
  return s + ")";
}

H5File::~H5File() { Close(); }

H5File& H5File::operator=(H5File&& o) noexcept {
  if (this != &o) {
    Close();
    id_ = o.id_;
    path_ = std::move(o.path_);
    o.id_ = -1;
  }
  return *this;
}

Status H5File::Close() {
  if (id_ >= 0) {
    herr_t e = H5Fclose(id_);
    id_ = -1;
    if (e < 0) return Status::IoError("H5File::Close(): closing '" + path_ + "' failed");
  }
  return Status::Ok();
}

StatusOr<H5File> H5File::Create(const std::string& path) {
  SilenceHdf5();
  H5File f;
  f.path_ = path;
  Hid fcpl{H5Pcreate(H5P_FILE_CREATE), H5Pclose};
  H5Pset_obj_track_times(fcpl.id, false);  // root group without times
  Hid fapl{H5Pcreate(H5P_FILE_ACCESS), H5Pclose};
  H5Pset_libver_bounds(fapl.id, H5F_LIBVER_V18, H5F_LIBVER_V18);
  f.id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.id, fapl.id);
  if (f.id_ < 0) return Status::IoError("H5File::Create(): cannot create '" + path + "'");
  return f;
}

StatusOr<H5File> H5File::Open(const std::string& path, bool writable) {
  SilenceHdf5();
  if (access(path.c_str(), F_OK) != 0) return Status::NotFound(path + ": file does not exist");
  if (H5Fis_hdf5(path.c_str()) <= 0)
    return Status::DataError(path + ": not an HDF5 file (truncated or foreign). Hint: delete it and re-run the stage.");
  H5File f;
  f.path_ = path;
  f.id_ = H5Fopen(path.c_str(), writable ? H5F_ACC_RDWR : H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f.id_ < 0) return Status::DataError(path + ": cannot open as HDF5 (truncated or corrupt)");
  return f;
}

Status H5File::CreateGroup(const std::string& name) {
  // Missing parents first, each with these properties: the library's own
  // intermediate groups would record creation times (bytes that differ
  // between otherwise identical runs).
  for (size_t pos = name.find('/', 1); pos != std::string::npos; pos = name.find('/', pos + 1))
    if (!Exists(name.substr(0, pos))) ZSNAV_RETURN_IF_ERROR(CreateGroup(name.substr(0, pos)));
  Hid gcpl{H5Pcreate(H5P_GROUP_CREATE), H5Pclose};
  H5Pset_obj_track_times(gcpl.id, false);
  H5Pset_link_creation_order(gcpl.id, H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
  Hid g{H5Gcreate2(id_, name.c_str(), H5P_DEFAULT, gcpl.id, H5P_DEFAULT), H5Gclose};
  if (g.id < 0) return Status::IoError(Where(name) + ": cannot create group");
  return Status::Ok();
}

bool H5File::Exists(const std::string& name) const {
  if (name == "/") return true;
  // Check each prefix, as H5Lexists requires.
  size_t pos = 1;
  while (true) {
    size_t end = name.find('/', pos);
    std::string prefix = name.substr(0, end);
    if (H5Lexists(id_, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    if (end == std::string::npos) return true;
    pos = end + 1;
  }
}

StatusOr<std::vector<std::string>> H5File::List(const std::string& group) const {
  if (!Exists(group)) return Status::DataError(Where(group) + ": group missing");
  Hid g{H5Gopen2(id_, group.c_str(), H5P_DEFAULT), H5Gclose};
  if (g.id < 0) return Status::DataError(Where(group) + ": not a group");
  H5G_info_t info;
  H5Gget_info(g.id, &info);
  Hid gcpl{H5Gget_create_plist(g.id), H5Pclose};
  unsigned flags = 0;
  H5Pget_link_creation_order(gcpl.id, &flags);
  H5_index_t index = (flags & H5P_CRT_ORDER_TRACKED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME;
  std::vector<std::string> out;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    ssize_t n = H5Lget_name_by_idx(g.id, ".", index, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    std::string s(static_cast<size_t>(n), '\0');
    H5Lget_name_by_idx(g.id, ".", index, H5_ITER_INC, i, s.data(), n + 1, H5P_DEFAULT);
    out.push_back(s);
  }
  return out;
}

namespace {
Status SetAttrRaw(hid_t file, const std::string& where, const std::string& obj, const std::string& name, hid_t type,
                  const void* data) {
  Hid o{H5Oopen(file, obj.c_str(), H5P_DEFAULT), H5Oclose};
  if (o.id < 0) return Status::IoError(where + ": cannot open object for attribute '" + name + "'");
  if (H5Aexists(o.id, name.c_str()) > 0) H5Adelete(o.id, name.c_str());
  Hid space{H5Screate(H5S_SCALAR), H5Sclose};
  Hid a{H5Acreate2(o.id, name.c_str(), type, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  if (a.id < 0 || H5Awrite(a.id, type, data) < 0)
    return Status::IoError(where + ": cannot write attribute '" + name + "'");
  return Status::Ok();
}
}  // namespace

Status H5File::SetAttr(const std::string& obj, const std::string& name, const std::string& value) {
  // Variable-length UTF-8 string: what h5py reads as str.
  Hid t{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(t.id, H5T_VARIABLE);
  H5Tset_cset(t.id, H5T_CSET_UTF8);
  const char* p = value.c_str();
  return SetAttrRaw(id_, Where(obj), obj, name, t.id, &p);
}
Status H5File::SetAttr(const std::string& obj, const std::string& name, int64_t value) {
  return SetAttrRaw(id_, Where(obj), obj, name, H5T_NATIVE_INT64, &value);
}
Status H5File::SetAttr(const std::string& obj, const std::string& name, double value) {
  return SetAttrRaw(id_, Where(obj), obj, name, H5T_NATIVE_DOUBLE, &value);
}

bool H5File::HasAttr(const std::string& obj, const std::string& name) const {
  if (!Exists(obj)) return false;
  return H5Aexists_by_name(id_, obj.c_str(), name.c_str(), H5P_DEFAULT) > 0;
}

StatusOr<std::string> H5File::GetAttrString(const std::string& obj, const std::string& name) const {
  if (!HasAttr(obj, name)) return Status::DataError(Where(obj) + ": attribute '" + name + "' missing");
  Hid a{H5Aopen_by_name(id_, obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  Hid ft{H5Aget_type(a.id), H5Tclose};
  if (H5Tget_class(ft.id) != H5T_STRING)
    return Status::DataError(Where(obj) + ": attribute '" + name + "': expected string, got " + TypeString(ft.id));
  if (H5Tis_variable_str(ft.id) > 0) {
    Hid mt{H5Tcopy(H5T_C_S1), H5Tclose};
    H5Tset_size(mt.id, H5T_VARIABLE);
    H5Tset_cset(mt.id, H5Tget_cset(ft.id));
    char* p = nullptr;
    if (H5Aread(a.id, mt.id, &p) < 0) return Status::DataError(Where(obj) + ": cannot read attribute " + name);
    std::string s = p ? p : "";
    Hid space{H5Aget_space(a.id), H5Sclose};
    H5Dvlen_reclaim(mt.id, space.id, H5P_DEFAULT, &p);
    return s;
  }
  size_t n = H5Tget_size(ft.id);
  std::string s(n, '\0');
  Hid mt{H5Tcopy(H5T_C_S1), H5Tclose};
  H5Tset_size(mt.id, n);
  H5Tset_cset(mt.id, H5Tget_cset(ft.id));
  H5Aread(a.id, mt.id, s.data());
  s.resize(std::strlen(s.c_str()));
  return s;
}

StatusOr<int64_t> H5File::GetAttrInt(const std::string& obj, const std::string& name) const {
  if (!HasAttr(obj, name)) return Status::DataError(Where(obj) + ": attribute '" + name + "' missing");
  Hid a{H5Aopen_by_name(id_, obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  Hid ft{H5Aget_type(a.id), H5Tclose};
  if (H5Tget_class(ft.id) != H5T_INTEGER)
    return Status::DataError(Where(obj) + ": attribute '" + name + "': expected integer, got " + TypeString(ft.id));
  int64_t v = 0;
  H5Aread(a.id, H5T_NATIVE_INT64, &v);
  return v;
}

StatusOr<double> H5File::GetAttrDouble(const std::string& obj, const std::string& name) const {
  if (!HasAttr(obj, name)) return Status::DataError(Where(obj) + ": attribute '" + name + "' missing");
  Hid a{H5Aopen_by_name(id_, obj.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  double v = 0;
  H5Aread(a.id, H5T_NATIVE_DOUBLE, &v);
  return v;
}

Status H5File::CreateDataset(const std::string& name, hid_t type, const Dims& dims, const DatasetOptions& opt) {
  size_t slash = name.rfind('/');
  if (slash != std::string::npos && slash > 0 && !Exists(name.substr(0, slash)))
    ZSNAV_RETURN_IF_ERROR(CreateGroup(name.substr(0, slash)));
  Hid space{H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose};
  Hid dcpl{H5Pcreate(H5P_DATASET_CREATE), H5Pclose};
  H5Pset_obj_track_times(dcpl.id, false);
  bool any_zero = false;
  for (auto d : dims) any_zero |= (d == 0);
  if (!opt.chunk.empty() && !any_zero) {
    H5Pset_chunk(dcpl.id, static_cast<int>(opt.chunk.size()), opt.chunk.data());
    if (opt.shuffle) H5Pset_shuffle(dcpl.id);
    if (opt.gzip_level > 0) H5Pset_deflate(dcpl.id, static_cast<unsigned>(opt.gzip_level));
  }
  // Allocate at creation so the file layout does not depend on write order.
  H5Pset_alloc_time(dcpl.id, H5D_ALLOC_TIME_EARLY);
  H5Pset_fill_time(dcpl.id, H5D_FILL_TIME_ALLOC);
  Hid half{-1, H5Tclose};
  if (opt.float16) {
    if (!H5Tequal(type, H5T_NATIVE_FLOAT)) return Status::InvalidArgument(Where(name) + ": float16 storage needs float32 data");
    // IEEE 754 binary16: sign bit 15, exponent bits 10..14 (bias 15), mantissa bits 0..9.
    half.id = H5Tcopy(H5T_IEEE_F32LE);
    H5Tset_fields(half.id, 15, 10, 5, 0, 10);
    H5Tset_size(half.id, 2);
    H5Tset_ebias(half.id, 15);
  }
  Hid ds{H5Dcreate2(id_, name.c_str(), opt.float16 ? half.id : type, space.id, H5P_DEFAULT, dcpl.id, H5P_DEFAULT),
         H5Dclose};
  if (ds.id < 0) return Status::IoError(Where(name) + ": cannot create dataset " + DimsString(dims));
  return Status::Ok();
}

Status H5File::WriteRows(const std::string& name, hid_t type, hsize_t row0, const Dims& block, const void* data) {
  Hid ds{H5Dopen2(id_, name.c_str(), H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) return Status::IoError(Where(name) + ": dataset missing");
  for (auto d : block)
    if (d == 0) return Status::Ok();
  Hid fspace{H5Dget_space(ds.id), H5Sclose};
  Dims start(block.size(), 0);
  if (!start.empty()) start[0] = row0;
  if (!block.empty()) H5Sselect_hyperslab(fspace.id, H5S_SELECT_SET, start.data(), nullptr, block.data(), nullptr);
  Hid mspace{block.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(int(block.size()), block.data(), nullptr),
             H5Sclose};
  if (H5Dwrite(ds.id, type, mspace.id, fspace.id, H5P_DEFAULT, data) < 0)
    return Status::IoError(Where(name) + ": write of rows from " + std::to_string(row0) + " failed");
  return Status::Ok();
}

Status H5File::ReadRows(const std::string& name, hid_t type, hsize_t row0, const Dims& block, void* data) const {
  Hid ds{H5Dopen2(id_, name.c_str(), H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) return Status::DataError(Where(name) + ": dataset missing");
  for (auto d : block)
    if (d == 0) return Status::Ok();
  Hid fspace{H5Dget_space(ds.id), H5Sclose};
  Dims start(block.size(), 0);
  if (!start.empty()) start[0] = row0;
  if (!block.empty() &&
      H5Sselect_hyperslab(fspace.id, H5S_SELECT_SET, start.data(), nullptr, block.data(), nullptr) < 0)
    return Status::DataError(Where(name) + ": rows out of range");
  Hid mspace{block.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(int(block.size()), block.data(), nullptr),
             H5Sclose};
  if (H5Dread(ds.id, type, mspace.id, fspace.id, H5P_DEFAULT, data) < 0)
    return Status::DataError(Where(name) + ": read failed (truncated file?)");
  return Status::Ok();
}

StatusOr<Dims> H5File::ShapeOf(const std::string& name, hid_t type, const char* type_name) const {
  if (!Exists(name)) return Status::DataError(Where(name) + ": dataset missing");
  Hid ds{H5Dopen2(id_, name.c_str(), H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) return Status::DataError(Where(name) + ": not a dataset");
  Hid ft{H5Dget_type(ds.id), H5Tclose};
  Hid space{H5Dget_space(ds.id), H5Sclose};
  int rank = H5Sget_simple_extent_ndims(space.id);
  Dims d(static_cast<size_t>(rank));
  H5Sget_simple_extent_dims(space.id, d.data(), nullptr);
  if (!SameKind(ft.id, type))
    return Status::DataError(Where(name) + ": expected " + type_name + ", got " + TypeString(ft.id) + " " +
                             DimsString(d));
  return d;
}

Status H5File::CheckShape(const std::string& name, const Dims& got, const std::vector<long long>& expect) const {
  if (expect.empty()) return Status::Ok();
  bool ok = got.size() == expect.size();
  for (size_t i = 0; ok && i < got.size(); ++i) ok = expect[i] < 0 || static_cast<long long>(got[i]) == expect[i];
  if (ok) return Status::Ok();
  std::string e = "(";
  for (size_t i = 0; i < expect.size(); ++i)
    e += (i ? "," : "") + (expect[i] < 0 ? std::string("N") : std::to_string(expect[i]));
  return Status::DataError(Where(name) + ": expected shape " + e + "), got " + DimsString(got));
}

H5Rows::~H5Rows() {
  if (space_ >= 0) H5Sclose(space_);
  if (ds_ >= 0) H5Dclose(ds_);
}

H5Rows::H5Rows(H5Rows&& o) noexcept
    : ds_(o.ds_), space_(o.space_), rows_(o.rows_), cols_(o.cols_), where_(std::move(o.where_)) {
  o.ds_ = o.space_ = -1;
}

H5Rows& H5Rows::operator=(H5Rows&& o) noexcept {
  if (this != &o) {
    this->~H5Rows();
    ds_ = o.ds_, space_ = o.space_, rows_ = o.rows_, cols_ = o.cols_, where_ = std::move(o.where_);
    o.ds_ = o.space_ = -1;
  }
  return *this;
}

StatusOr<H5Rows> H5Rows::Open(const H5File& f, const std::string& name) {
  auto shape = f.Shape<float>(name);
  if (!shape.ok()) return shape.status();
  if (shape.value().size() != 2)
    return Status::DataError(f.path() + ":" + name + ": expected a 2-D dataset, found shape " +
                             DimsString(shape.value()));
  Hid dapl{H5Pcreate(H5P_DATASET_ACCESS), H5Pclose};
  H5Pset_chunk_cache(dapl.id, 0, 0, 1.0);
  H5Rows r;
  r.where_ = f.path() + ":" + name;
  r.ds_ = H5Dopen2(f.id(), name.c_str(), dapl.id);
  if (r.ds_ < 0) return Status::DataError(r.where_ + ": cannot open the dataset");
  r.space_ = H5Dget_space(r.ds_);
  r.rows_ = shape.value()[0], r.cols_ = shape.value()[1];
  return r;
}

Status H5Rows::Read(hsize_t row0, hsize_t n, float* out) const {
  if (n == 0) return Status::Ok();
  if (row0 + n > rows_)
    return Status::DataError(where_ + ": rows " + std::to_string(row0) + ".." + std::to_string(row0 + n) +
                             " asked, the dataset has " + std::to_string(rows_));
  const hsize_t start[2] = {row0, 0}, count[2] = {n, cols_};
  // The file space is per reader, and a reader belongs to one thread.
  if (H5Sselect_hyperslab(space_, H5S_SELECT_SET, start, nullptr, count, nullptr) < 0)
    return Status::DataError(where_ + ": bad row selection");
  Hid mspace{H5Screate_simple(2, count, nullptr), H5Sclose};
  if (H5Dread(ds_, H5T_NATIVE_FLOAT, mspace.id, space_, H5P_DEFAULT, out) < 0)
    return Status::DataError(where_ + ": read failed (truncated file?)");
  return Status::Ok();
}

}  // namespace zsnav::pipeline
