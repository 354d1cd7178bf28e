#include "stages/python/artifact_reader.h"

#include <hdf5.h>
#include <pybind11/numpy.h>

#include <cstring>
#include <stdexcept>
#include <vector>

namespace py = pybind11;

namespace zsnav::python {
namespace {

// Closes an HDF5 id when it leaves scope.
struct Id {
  hid_t id;
  herr_t (*close)(hid_t);
  ~Id() {
    if (id >= 0) close(id);
  }
};

std::vector<py::ssize_t> Shape(hid_t space) {
  const int rank = H5Sget_simple_extent_ndims(space);
  std::vector<hsize_t> d(size_t(std::max(rank, 0)));
  if (rank > 0) H5Sget_simple_extent_dims(space, d.data(), nullptr);
  return std::vector<py::ssize_t>(d.begin(), d.end());
}

// The NumPy dtype and HDF5 memory type of a stored integer or float type.
bool MemoryType(hid_t type, py::dtype* dt, hid_t* mem) {
  const H5T_class_t c = H5Tget_class(type);
  const size_t size = H5Tget_size(type);
  if (c == H5T_FLOAT) {
    *dt = size == 8 ? py::dtype::of<double>() : py::dtype::of<float>();
    *mem = size == 8 ? H5T_NATIVE_DOUBLE : H5T_NATIVE_FLOAT;
    return true;
  }
  if (c != H5T_INTEGER) return false;
  const bool sign = H5Tget_sign(type) == H5T_SGN_2;
  switch (size) {
    case 1: *dt = sign ? py::dtype::of<int8_t>() : py::dtype::of<uint8_t>(), *mem = sign ? H5T_NATIVE_INT8 : H5T_NATIVE_UINT8; return true;
    case 2: *dt = sign ? py::dtype::of<int16_t>() : py::dtype::of<uint16_t>(), *mem = sign ? H5T_NATIVE_INT16 : H5T_NATIVE_UINT16; return true;
    case 4: *dt = sign ? py::dtype::of<int32_t>() : py::dtype::of<uint32_t>(), *mem = sign ? H5T_NATIVE_INT32 : H5T_NATIVE_UINT32; return true;
    case 8: *dt = sign ? py::dtype::of<int64_t>() : py::dtype::of<uint64_t>(), *mem = sign ? H5T_NATIVE_INT64 : H5T_NATIVE_UINT64; return true;
    default: return false;
  }
}

// Strings (fixed or variable length) as a list of str, or one str.
py::object ReadStrings(hid_t obj, hid_t type, hid_t space, bool attr, const std::string& where) {
  const hssize_t n = std::max<hssize_t>(1, H5Sget_simple_extent_npoints(space));
  const bool scalar = H5Sget_simple_extent_ndims(space) == 0;
  std::vector<std::string> out;
  if (H5Tis_variable_str(type) > 0) {
    Id mem{H5Tcopy(H5T_C_S1), H5Tclose};
    H5Tset_size(mem.id, H5T_VARIABLE);
    H5Tset_cset(mem.id, H5Tget_cset(type));
    std::vector<char*> p(size_t(n), nullptr);
    herr_t r = attr ? H5Aread(obj, mem.id, p.data()) : H5Dread(obj, mem.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, p.data());
    if (r < 0) throw std::runtime_error(where + ": cannot read its strings");
    for (char* c : p) out.push_back(c ? c : "");
    H5Dvlen_reclaim(mem.id, space, H5P_DEFAULT, p.data());
  } else {
    const size_t size = H5Tget_size(type);
    std::vector<char> buf(size * size_t(n));
    herr_t r = attr ? H5Aread(obj, type, buf.data()) : H5Dread(obj, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data());
    if (r < 0) throw std::runtime_error(where + ": cannot read its strings");
    for (hssize_t i = 0; i < n; ++i) {
      const char* b = buf.data() + size_t(i) * size;
      out.emplace_back(b, strnlen(b, size));
    }
  }
  if (scalar) return py::str(out[0]);
  py::list l;
  for (auto& s : out) l.append(s);
  return l;
}

py::object ReadValue(hid_t obj, bool attr, const std::string& where) {
  Id type{attr ? H5Aget_type(obj) : H5Dget_type(obj), H5Tclose};
  Id space{attr ? H5Aget_space(obj) : H5Dget_space(obj), H5Sclose};
  if (H5Tget_class(type.id) == H5T_STRING) return ReadStrings(obj, type.id, space.id, attr, where);
  py::dtype dt;
  hid_t mem = -1;
  if (!MemoryType(type.id, &dt, &mem))
    throw std::runtime_error(where + ": expected an integer, float or string type, found HDF5 class " +
                             std::to_string(int(H5Tget_class(type.id))));
  py::array a(dt, Shape(space.id));
  herr_t r = attr ? H5Aread(obj, mem, a.mutable_data())
                  : H5Dread(obj, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.mutable_data());
  if (r < 0) throw std::runtime_error(where + ": cannot read it");
  if (attr && a.ndim() == 0) return a.attr("item")();  // a scalar attribute as a Python number
  return std::move(a);
}

struct Visit {
  std::string path;
  py::dict attrs, datasets;
  std::string error;
};

void ReadAttrs(hid_t obj, const std::string& name, Visit* v) {
  H5O_info_t info;
  if (H5Oget_info2(obj, &info, H5O_INFO_NUM_ATTRS) < 0) return;
  py::dict d;
  for (hsize_t i = 0; i < info.num_attrs; ++i) {
    Id a{H5Aopen_by_idx(obj, ".", H5_INDEX_CRT_ORDER, H5_ITER_INC, i, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
    if (a.id < 0) {  // files without creation-order tracking
      a.id = H5Aopen_by_idx(obj, ".", H5_INDEX_NAME, H5_ITER_INC, i, H5P_DEFAULT, H5P_DEFAULT);
      if (a.id < 0) continue;
    }
    char buf[1024];
    H5Aget_name(a.id, sizeof buf, buf);
    d[py::str(buf)] = ReadValue(a.id, true, v->path + ":" + name + "@" + buf);
  }
  if (py::len(d)) v->attrs[py::str(name)] = d;
}

// HDF5 (C) calls this: a failure is kept in the Visit and stops the walk.
herr_t OnObject(hid_t root, const char* name, const H5O_info_t* info, void* data) {
  auto* v = static_cast<Visit*>(data);
  try {
    const std::string n = std::string(name) == "." ? "/" : "/" + std::string(name);
    Id obj{H5Oopen(root, name, H5P_DEFAULT), H5Oclose};
    if (obj.id < 0) return 0;
    ReadAttrs(obj.id, n, v);
    if (info->type == H5O_TYPE_DATASET) v->datasets[py::str(n)] = ReadValue(obj.id, false, v->path + ":" + n);
    return 0;
  } catch (const std::exception& e) {
    v->error = e.what();
    return -1;
  }
}

}  // namespace

py::dict ReadArtifact(const std::string& path) {
  H5E_auto2_t func;
  void* client;
  H5Eget_auto2(H5E_DEFAULT, &func, &client);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // our messages, not HDF5's stack dump
  Id f{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (f.id < 0) {
    H5Eset_auto2(H5E_DEFAULT, func, client);
    throw std::runtime_error(path + ": cannot open as HDF5 (missing, or not an HDF5 file)");
  }
  Visit v{path, {}, {}, ""};
  herr_t r = H5Ovisit2(f.id, H5_INDEX_NAME, H5_ITER_INC, OnObject, &v, H5O_INFO_BASIC);
  H5Eset_auto2(H5E_DEFAULT, func, client);
  if (!v.error.empty()) throw std::runtime_error(v.error);
  if (r < 0) throw std::runtime_error(path + ": cannot walk its groups");
  py::dict out;
  out["attrs"] = v.attrs.contains("/") ? py::object(v.attrs["/"]) : py::object(py::dict());
  out["object_attrs"] = v.attrs;
  out["datasets"] = v.datasets;
  return out;
}

}  // namespace zsnav::python
