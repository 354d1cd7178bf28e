// A thin RAII layer over HDF5's C API (the C++ API throws; we return Status).
//
// Files are written byte-reproducibly: object modification times are not
// tracked, so the same data written in the same order gives the same bytes.
// Readers check dtype and shape and name file, dataset, expected and found.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace zsnav::pipeline {

// Element type tags and their HDF5 native types.
template <typename T>
struct H5Type;
template <>
struct H5Type<int8_t> {
  static hid_t id() { return H5T_NATIVE_INT8; }
  static constexpr const char* name = "int8";
};
template <>
struct H5Type<uint8_t> {
  static hid_t id() { return H5T_NATIVE_UINT8; }
  static constexpr const char* name = "uint8";
};
template <>
struct H5Type<uint16_t> {
  static hid_t id() { return H5T_NATIVE_UINT16; }
  static constexpr const char* name = "uint16";
};
template <>
struct H5Type<int16_t> {
  static hid_t id() { return H5T_NATIVE_INT16; }
  static constexpr const char* name = "int16";
};
template <>
struct H5Type<int32_t> {
  static hid_t id() { return H5T_NATIVE_INT32; }
  static constexpr const char* name = "int32";
};
template <>
struct H5Type<int64_t> {
  static hid_t id() { return H5T_NATIVE_INT64; }
  static constexpr const char* name = "int64";
};
template <>
struct H5Type<float> {
  static hid_t id() { return H5T_NATIVE_FLOAT; }
  static constexpr const char* name = "float32";
};
template <>
struct H5Type<double> {
  static hid_t id() { return H5T_NATIVE_DOUBLE; }
  static constexpr const char* name = "float64";
};

using Dims = std::vector<hsize_t>;
std::string DimsString(const Dims& d);  // "(4,96,128)"

// Options of a dataset being created.
struct DatasetOptions {
  Dims chunk;          // empty: contiguous
  int gzip_level = 0;  // 0: no compression (needs chunk)
  bool shuffle = false;
  // float32 data stored as IEEE half precision (numpy float16 in h5py);
  // HDF5 converts on write and read, so callers read it back as float.
  bool float16 = false;
};

class H5File {
 public:
  H5File() = default;
  ~H5File();
  H5File(H5File&& o) noexcept : id_(o.id_), path_(std::move(o.path_)) { o.id_ = -1; }
  H5File& operator=(H5File&& o) noexcept;
  H5File(const H5File&) = delete;
  H5File& operator=(const H5File&) = delete;

  // Creates (truncates) a file for writing.
  static StatusOr<H5File> Create(const std::string& path);
  // Opens an existing file; the error says if it is missing or not HDF5.
  static StatusOr<H5File> Open(const std::string& path, bool writable = false);

  bool is_open() const { return id_ >= 0; }
  hid_t id() const { return id_; }
  const std::string& path() const { return path_; }
  Status Close();

  // Groups: "/a/b" creates intermediate groups.
  Status CreateGroup(const std::string& name);
  bool Exists(const std::string& name) const;
  // Names of the members of a group, in the file's (creation) order.
  StatusOr<std::vector<std::string>> List(const std::string& group) const;

  // Attributes on an object ("/" for the file root).
  Status SetAttr(const std::string& obj, const std::string& name, const std::string& value);
  Status SetAttr(const std::string& obj, const std::string& name, int64_t value);
  Status SetAttr(const std::string& obj, const std::string& name, double value);
  StatusOr<std::string> GetAttrString(const std::string& obj, const std::string& name) const;
  StatusOr<int64_t> GetAttrInt(const std::string& obj, const std::string& name) const;
  StatusOr<double> GetAttrDouble(const std::string& obj, const std::string& name) const;
  bool HasAttr(const std::string& obj, const std::string& name) const;

  // Whole-dataset write.
  template <typename T>
  Status Write(const std::string& name, const Dims& dims, const T* data, const DatasetOptions& opt = {}) {
    ZSNAV_RETURN_IF_ERROR(CreateDataset(name, H5Type<T>::id(), dims, opt));
    return WriteRows(name, H5Type<T>::id(), 0, dims, data);
  }
  template <typename T>
  Status Write(const std::string& name, const std::vector<T>& v) {
    return Write(name, Dims{v.size()}, v.data());
  }
  // Pre-sized dataset filled row block by row block (streaming writers).
  template <typename T>
  Status Create(const std::string& name, const Dims& dims, const DatasetOptions& opt = {}) {
    return CreateDataset(name, H5Type<T>::id(), dims, opt);
  }
  // Writes rows [row0, row0 + block[0]) of a dataset created with Create().
  template <typename T>
  Status WriteBlock(const std::string& name, hsize_t row0, const Dims& block, const T* data) {
    return WriteRows(name, H5Type<T>::id(), row0, block, data);
  }

  // Shape of a dataset, with its element type checked against T.
  template <typename T>
  StatusOr<Dims> Shape(const std::string& name) const {
    return ShapeOf(name, H5Type<T>::id(), H5Type<T>::name);
  }
  // Whole-dataset read; `expect` (if non-empty) is checked, -1 entries free.
  template <typename T>
  Status Read(const std::string& name, std::vector<T>* out, Dims* dims = nullptr,
              const std::vector<long long>& expect = {}) const {
    auto s = ShapeOf(name, H5Type<T>::id(), H5Type<T>::name);
    if (!s.ok()) return s.status();
    ZSNAV_RETURN_IF_ERROR(CheckShape(name, s.value(), expect));
    size_t n = 1;
    for (auto d : s.value()) n *= d;
    out->resize(n);
    if (dims) *dims = s.value();
    return ReadRows(name, H5Type<T>::id(), 0, s.value(), out->data());
  }
  // Reads rows [row0, row0 + block[0]).
  template <typename T>
  Status ReadBlock(const std::string& name, hsize_t row0, const Dims& block, T* out) const {
    return ReadRows(name, H5Type<T>::id(), row0, block, out);
  }

  // A shape against `expect` (-1 entries free); the error names the dataset.
  Status CheckShape(const std::string& name, const Dims& got, const std::vector<long long>& expect) const;

 private:
  Status CreateDataset(const std::string& name, hid_t type, const Dims& dims, const DatasetOptions& opt);
  Status WriteRows(const std::string& name, hid_t type, hsize_t row0, const Dims& block, const void* data);
  Status ReadRows(const std::string& name, hid_t type, hsize_t row0, const Dims& block, void* data) const;
  StatusOr<Dims> ShapeOf(const std::string& name, hid_t type, const char* type_name) const;
  std::string Where(const std::string& name) const { return path_ + ":" + name; }

  hid_t id_ = -1;
  std::string path_;
};

// A 2-D float dataset held open for many small reads of row blocks (the
// navigation readers stream one state's rows per step): opening it once
// saves HDF5's name lookup and dataset set-up on every read. The chunk
// cache is off, since random single-state reads would only churn it.
// Float16 datasets are converted to float by HDF5 as usual. Holds a
// reference to the file's HDF5 object, so it outlives the H5File it came
// from only if that file stays open (keep both together).
class H5Rows {
 public:
  H5Rows() = default;
  ~H5Rows();
  H5Rows(H5Rows&& o) noexcept;
  H5Rows& operator=(H5Rows&& o) noexcept;
  H5Rows(const H5Rows&) = delete;
  H5Rows& operator=(const H5Rows&) = delete;

  static StatusOr<H5Rows> Open(const H5File& f, const std::string& name);
  hsize_t rows() const { return rows_; }
  hsize_t cols() const { return cols_; }
  // Rows [row0, row0 + n) into out (n * cols() floats).
  Status Read(hsize_t row0, hsize_t n, float* out) const;

 private:
  hid_t ds_ = -1, space_ = -1;
  hsize_t rows_ = 0, cols_ = 0;
  std::string where_;
};

}  // namespace zsnav::pipeline
