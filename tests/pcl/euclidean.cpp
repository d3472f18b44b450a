// PCL's EuclideanClusterExtraction on a PCD file, as a reference for
// hazardd's clustering (tests/pcl.rs builds and runs it where PCL is
// installed). Usage: euclidean CLOUD.pcd TOLERANCE MIN MAX [REPEATS]
// Prints "ms <median extraction time, kd-tree build included>", then
// "search_ms <median extraction time over a kd-tree built beforehand,
// with unsorted radius search>" (PCL at its fastest), then one line per
// cluster: its member indices, ascending.
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 5) {
    std::fprintf(stderr, "usage: %s CLOUD.pcd TOLERANCE MIN MAX [REPEATS]\n", argv[0]);
    return 2;
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  if (pcl::io::loadPCDFile<pcl::PointXYZ>(argv[1], *cloud) != 0) {
    std::fprintf(stderr, "cannot read %s\n", argv[1]);
    return 1;
  }
  const double tol = std::atof(argv[2]);
  const long min_size = std::atol(argv[3]);
  const long max_size = std::atol(argv[4]);
  const int repeats = argc > 5 ? std::atoi(argv[5]) : 1;
  using Tree = pcl::search::KdTree<pcl::PointXYZ>;
  // The median time of `repeats` extractions over the tree `make_tree`
  // returns (its build inside the clock); the last run's clusters in `out`.
  auto median_ms = [&](auto make_tree, std::vector<pcl::PointIndices>& out) {
    std::vector<double> times;
    for (int r = 0; r < repeats; ++r) {
      out.clear();
      auto t0 = std::chrono::steady_clock::now();
      Tree::Ptr tree = make_tree();
      pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
      ec.setClusterTolerance(tol);
      ec.setMinClusterSize(min_size);
      ec.setMaxClusterSize(max_size);
      ec.setSearchMethod(tree);
      ec.setInputCloud(cloud);
      ec.extract(out);
      auto t1 = std::chrono::steady_clock::now();
      times.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
    }
    std::sort(times.begin(), times.end());
    return times[times.size() / 2];
  };
  std::vector<pcl::PointIndices> clusters, again;
  std::printf("ms %.3f\n", median_ms([&] {
    Tree::Ptr tree(new Tree);
    tree->setInputCloud(cloud);
    return tree;
  }, clusters));
  // The same extraction over a tree built outside the clock, without
  // sorting the radius searches' results.
  Tree::Ptr unsorted(new Tree(false));
  unsorted->setInputCloud(cloud);
  std::printf("search_ms %.3f\n", median_ms([&] { return unsorted; }, again));
  for (auto& c : clusters) {
    std::sort(c.indices.begin(), c.indices.end());
    for (size_t i = 0; i < c.indices.size(); ++i) {
      std::printf(i ? " %d" : "%d", c.indices[i]);
    }
    std::printf("\n");
  }
  return 0;
}
