#pragma once
// ParaView output: one VTU (unstructured grid of vertices, ASCII) per snapshot and a PVD index
// that lists them with their times. VTK's own library is far heavier than these ~60 lines of XML.
#include <cstdio>
#include <filesystem>
#include <fmt/format.h>
#include <string>
#include <utility>
#include <vector>

namespace dem::io {

struct PointField {
  std::string name;
  int components;             // 1 or 3
  std::vector<double> values; // components * n
};

inline void write_vtu(const std::filesystem::path& file, const std::vector<double>& xyz,
                      const std::vector<PointField>& fields) {
  const std::size_t n = xyz.size() / 3;
  const auto tmp = file.string() + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "w");
  if (!f) throw std::runtime_error("cannot write " + file.string());
  fmt::print(f,
             "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" "
             "byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n<Piece NumberOfPoints=\"{}\" "
             "NumberOfCells=\"{}\">\n<PointData>\n",
             n, n);
  for (const auto& fd : fields) {
    fmt::print(
        f, "<DataArray type=\"Float64\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"ascii\">\n",
        fd.name, fd.components);
    for (double v : fd.values)
      fmt::print(f, "{:.8g} ", v);
    fmt::print(f, "\n</DataArray>\n");
  }
  fmt::print(f, "</PointData>\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" "
                "format=\"ascii\">\n");
  for (double v : xyz)
    fmt::print(f, "{:.9g} ", v);
  fmt::print(f, "\n</DataArray>\n</Points>\n<Cells>\n<DataArray type=\"Int64\" "
                "Name=\"connectivity\" format=\"ascii\">\n");
  for (std::size_t k = 0; k < n; ++k)
    fmt::print(f, "{} ", k);
  fmt::print(f, "\n</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
  for (std::size_t k = 0; k < n; ++k)
    fmt::print(f, "{} ", k + 1);
  fmt::print(f, "\n</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
  for (std::size_t k = 0; k < n; ++k)
    fmt::print(f, "1 ");
  fmt::print(f, "\n</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
  std::fclose(f);
  std::filesystem::rename(tmp, file);
}

// snapshots: (time, file name relative to the PVD's folder)
inline void write_pvd(const std::filesystem::path& file,
                      const std::vector<std::pair<double, std::string>>& snapshots) {
  const auto tmp = file.string() + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "w");
  if (!f) throw std::runtime_error("cannot write " + file.string());
  fmt::print(
      f, "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n");
  for (const auto& [t, name] : snapshots)
    fmt::print(f, "<DataSet timestep=\"{:.9g}\" group=\"\" part=\"0\" file=\"{}\"/>\n", t, name);
  fmt::print(f, "</Collection>\n</VTKFile>\n");
  std::fclose(f);
  std::filesystem::rename(tmp, file);
}

} // namespace dem::io
