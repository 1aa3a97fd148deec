// Rewrite an OpenVDB file with given compression flags, using the real library, so that the
// fixtures cover every codec (pyopenvdb 10 always writes Blosc + active mask).
// Usage: vdb_recompress IN.vdb OUT.vdb FLAGS  (FLAGS: 0 none, 1 zip, 2 active mask, 4 blosc; OR'ed)
#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <cstdlib>
#include <iostream>

int main(int argc, char** argv)
{
    if (argc != 4) {
        std::cerr << "usage: vdb_recompress IN.vdb OUT.vdb FLAGS\n";
        return 2;
    }
    openvdb::initialize();
    openvdb::io::File in(argv[1]);
    in.open();
    openvdb::GridPtrVecPtr grids = in.getGrids();
    openvdb::MetaMap::Ptr meta = in.getMetadata();
    in.close();
    openvdb::io::File out(argv[2]);
    out.setCompression(static_cast<uint32_t>(std::atoi(argv[3])));
    out.write(*grids, *meta);
    out.close();
    return 0;
}
