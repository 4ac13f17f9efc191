// vdb.cpp: OpenVDB files, behind a C interface (vdb.h).
//
// Built as a shared module that vdb.c loads on the first VDB file, so a
// NRRD render pays nothing for OpenVDB and its libraries (TBB, Blosc).
// Every OpenVDB call stays in this file; every exception is caught and
// becomes a status with one line of message.
//
// A grid's index (i, j, k) is the centre of a voxel; world = index * M
// (OpenVDB's row-vector matrices).  nimbus's box spans the voxels' cells:
// from world(lo - 1/2) to world(hi + 1/2) over the voxels read (read_box:
// the active bounding box and one voxel more each side), as a NRRD box
// spans its texels' cells.
#include <openvdb/io/Archive.h>
#include <openvdb/io/GridDescriptor.h>
#include <openvdb/io/Stream.h>
#include <openvdb/openvdb.h>
#include <openvdb/tools/Count.h>
#include <openvdb/tools/Dense.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/LevelSetSphere.h>
#include <openvdb/tools/LevelSetUtil.h>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "downsample.h"
#include "occupancy.h"
#include "vdb.h"

namespace
{

nb_status fail(nb_err *err, nb_status s, const std::string &msg)
{
    if (err)
        std::snprintf(err->msg, sizeof err->msg, "%s", msg.c_str());
    return s;
}

void init()
{
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
}

using heads = std::vector<openvdb::GridBase::Ptr>; // a file's grids, their trees not read

std::string list_grids(const heads &grids)
{
    std::string s;
    for (const auto &g : grids)
        s += (s.empty() ? "" : ", ") + g->getName() + " (" + g->valueType() + ")";
    return s.empty() ? "none" : s;
}

bool readable(const openvdb::GridBase::Ptr &g);

// A grid's own metadata: what its author put there (a creator, a frame, a
// simulation's units), not what OpenVDB writes itself (its name, class,
// half-float flag, file_* figures) or nimbus (its box).
openvdb::MetaMap user_meta(const openvdb::MetaMap &g)
{
    static const char *const own[] = {
        openvdb::GridBase::META_GRID_CLASS,
        openvdb::GridBase::META_GRID_NAME,
        openvdb::GridBase::META_SAVE_HALF_FLOAT,
        openvdb::GridBase::META_IS_LOCAL_SPACE,
        openvdb::GridBase::META_FILE_BBOX_MIN,
        openvdb::GridBase::META_FILE_BBOX_MAX,
        openvdb::GridBase::META_FILE_COMPRESSION,
        openvdb::GridBase::META_FILE_MEM_BYTES,
        openvdb::GridBase::META_FILE_VOXEL_COUNT,
        openvdb::GridBase::META_FILE_DELAYED_LOAD,
        "nimbus_index_min",
        "nimbus_index_max",
    };
    openvdb::MetaMap m;
    for (auto it = g.beginMeta(); it != g.endMeta(); ++it) {
        bool mine = true;
        for (const char *o : own)
            mine = mine && it->first != o;
        if (mine && it->second)
            m.insertMeta(it->first, *it->second);
    }
    return m;
}

// "; metadata: name=value, ..." for nimbus info, or "".
std::string meta_text(const openvdb::MetaMap &g)
{
    const openvdb::MetaMap m = user_meta(g);
    std::string s;
    for (auto it = m.beginMeta(); it != m.endMeta(); ++it) {
        std::string v = it->second->str();
        if (v.size() > 40)
            v = v.substr(0, 37) + "...";
        s += (s.empty() ? "; metadata: " : ", ") + it->first + "=" + v;
    }
    return s;
}

// The grids, a line each, for nimbus info: what a user picks among.
template <typename G> void value_range(const openvdb::GridBase::Ptr &g, char *buf, size_t cap)
{
    const auto mm = openvdb::tools::minMax(openvdb::gridPtrCast<G>(g)->tree());
    std::snprintf(buf, cap, ", values %.6g .. %.6g", (double)mm.min(), (double)mm.max());
}

// The voxels nimbus reads: those of the box a VDB nimbus wrote declares (its
// texels, margins of zeros included: nimbus_index_min, nimbus_index_max)
// where it holds the active voxels; else the active box and one voxel more
// on each side, so that values fade to the background past the last active
// voxel as OpenVDB's trilinear sampler (tools::BoxSampler) has them, where
// nimbus's texel-centre rule would hold the last voxel's value to the box.
openvdb::CoordBBox read_box(const openvdb::GridBase &g, const openvdb::CoordBBox &active)
{
    const auto lo = g.getMetadata<openvdb::Vec3IMetadata>("nimbus_index_min");
    const auto hi = g.getMetadata<openvdb::Vec3IMetadata>("nimbus_index_max");
    if (lo && hi) {
        const openvdb::CoordBBox d(openvdb::Coord(lo->value()), openvdb::Coord(hi->value()));
        if (!d.empty() && (active.empty() || d.isInside(active)))
            return d;
    }
    if (active.empty())
        return active;
    openvdb::CoordBBox b = active;
    b.expand(1);
    return b;
}

// The bytes grid g's tree holds once read (its topology is enough): its
// leaves' values and masks (a double grid's and their float copy).
double tree_bytes(const openvdb::GridBase &g)
{
    const double value = g.isType<openvdb::DoubleGrid>() ? 8.0 + 4.0 : 4.0;
    return (double)g.baseTree().leafCount() * (512.0 * value + 128.0);
}

// read(i, check): grid i read whole, unless check, given it with its
// topology only, says no (one grid at a time: one grid's memory at most).
// A grid whose tree would take more than max_bytes (8 bytes a value of its
// leaves) is listed from its topology, its values not read.
using read_fn = std::function<openvdb::GridBase::Ptr(
    size_t, const std::function<bool(const openvdb::GridBase &)> &)>;
void list_into(const heads &grids, const read_fn &read, const nb_vdb_request *rq, char *out,
               size_t cap)
{
    size_t at = 0;
    for (size_t i = 0; i < grids.size(); i++) {
        const openvdb::GridBase &h = *grids[i];
        openvdb::CoordBBox bb, rb; // active, and what nimbus reads
        unsigned long long active = 0;
        double tree = 0;
        const openvdb::GridBase::Ptr g = read(i, [&](const openvdb::GridBase &t) {
            bb = t.evalActiveVoxelBoundingBox();
            rb = read_box(t, bb);
            active = (unsigned long long)t.activeVoxelCount();
            tree = tree_bytes(t);
            return tree <= rq->max_bytes;
        });
        const openvdb::Vec3d vs = h.voxelSize();
        char range[96] = "";
        if (!g)
            std::snprintf(range, sizeof range, ", values not read (a tree of %.0f MiB)",
                          tree / (1 << 20));
        else if (g->isType<openvdb::FloatGrid>())
            value_range<openvdb::FloatGrid>(g, range, sizeof range);
        else if (g->isType<openvdb::DoubleGrid>())
            value_range<openvdb::DoubleGrid>(g, range, sizeof range);
        int n[3], r[3];
        for (int a = 0; a < 3; a++) {
            n[a] = bb.empty() ? 0 : bb.dim()[a];
            r[a] = rb.empty() ? 0 : rb.dim()[a];
        }
        const double voxel[3] = { vs[0], vs[1], vs[2] };
        double need[NB_LIGHT_PATHS]; // MiB, each light path's (its default direction)
        for (int l = 0; l < NB_LIGHT_PATHS; l++)
            need[l] = nb_vdb_bytes(r, voxel, 0, 0, tree, 1u << l, rq->light_dir) / (1 << 20);
        char index[96] = "";
        if (!bb.empty())
            std::snprintf(index, sizeof index, " (index %d, %d, %d .. %d, %d, %d)", bb.min()[0],
                          bb.min()[1], bb.min()[2], bb.max()[0], bb.max()[1], bb.max()[2]);
        int k = std::snprintf(
            out + at, cap - at,
            "%s (%s%s, %s): voxels %.6g x %.6g x %.6g, %llu active in %d x %d x %d%s%s%s%d x "
            "%d x %d texels, %.1f MiB in nimbus (%.1f with --light volume, %.1f with --light "
            "deep)%s\n",
            h.getName().c_str(), h.valueType().c_str(), h.saveFloatAsHalf() ? " saved as half" : "",
            openvdb::GridBase::gridClassToString(h.getGridClass()).c_str(), vs[0], vs[1], vs[2],
            active, n[0], n[1], n[2], index, range,
            readable(grids[i]) ? ", read as " : ", not read by nimbus; it would be ", r[0], r[1],
            r[2], need[NB_LIGHT_MARCH], need[NB_LIGHT_VOLUME], need[NB_LIGHT_DEEP],
            meta_text(h).c_str());
        if (k < 0 || (size_t)k >= cap - at)
            break;
        at += (size_t)k;
    }
}

// A grid nimbus reads: a float grid, or a double one (its values cast).
bool readable(const openvdb::GridBase::Ptr &g)
{
    return g->isType<openvdb::FloatGrid>() || g->isType<openvdb::DoubleGrid>();
}

openvdb::FloatGrid::Ptr as_float(const openvdb::GridBase::Ptr &g)
{
    if (g->isType<openvdb::FloatGrid>())
        return openvdb::gridPtrCast<openvdb::FloatGrid>(g);
    const openvdb::DoubleGrid::Ptr d = openvdb::gridPtrCast<openvdb::DoubleGrid>(g);
    openvdb::FloatGrid::Ptr f =
        openvdb::FloatGrid::create(std::make_shared<openvdb::FloatTree>(d->tree()));
    f->setTransform(d->transform().copy());
    f->setName(d->getName());
    f->setGridClass(d->getGridClass());
    return f;
}

// The grid to read: by name, else "density", else the only float grid; its
// index in grids, or -1 (refused: *st and err say why).
long pick(const heads &grids, const char *want, const std::string &path, nb_status *st, nb_err *err)
{
    std::vector<std::string> floats;
    for (const auto &g : grids)
        if (readable(g))
            floats.push_back(g->getName());
    std::string name;
    if (want && *want) {
        name = want;
    } else if (std::find(floats.begin(), floats.end(), "density") != floats.end()) {
        name = "density";
    } else if (floats.size() == 1) {
        name = floats[0];
    } else {
        *st = fail(err, NB_ERR_FORMAT,
                   path +
                       (floats.empty() ? ": no float grid in the file; its grids: "
                                       : ": several float grids and none named density "
                                         "(pick one with --grid); its grids: ") +
                       list_grids(grids));
        return -1;
    }
    // NAME#K: the K-th float grid of that name (a file may hold several)
    int nth = 0;
    const size_t hash = name.rfind('#');
    if (hash != std::string::npos && hash + 1 < name.size() &&
        name.find_first_not_of("0123456789", hash + 1) == std::string::npos &&
        name.size() - hash <= 6) {
        nth = std::atoi(name.c_str() + hash + 1);
        name = name.substr(0, hash);
    }
    std::vector<long> same;
    for (size_t i = 0; i < grids.size(); i++)
        if (grids[i]->getName() == name && readable(grids[i]))
            same.push_back((long)i);
    if (same.size() == 1 && nth <= 1)
        return same[0];
    if (same.size() > 1 && nth >= 1 && nth <= (int)same.size())
        return same[(size_t)nth - 1];
    if (same.size() > 1) {
        *st = fail(err, NB_ERR_ARG,
                   path + ": " + std::to_string(same.size()) + " float grids are named '" + name +
                       "': pick one with --grid '" + name + "#1' .. '" + name + "#" +
                       std::to_string(same.size()) + "' (in the file's order)");
        return -1;
    }
    *st = fail(err, NB_ERR_ARG,
               path + ": no float grid '" + name + (nth ? "#" + std::to_string(nth) : "") +
                   "'; its grids: " + list_grids(grids));
    return -1;
}

// A file's bytes as a stream that, past its end, gives zeros (up to 1 MiB,
// then the end) and remembers it did.  OpenVDB does not check every read:
// past the end of a truncated file its numbers were whatever the memory
// held (a file 2 bytes short loaded with garbage up to 1e20, and a chunk
// size read from nowhere asked for 140 TB).  Zeros make those reads
// harmless; the overrun refuses the file.  The bytes are given a window of
// WINDOW at a time; of a mapped file, the pages of a window left are
// dropped from this process's memory (they stay in the page cache), so
// reading through a file costs a window, not the file.
class bytes_buf : public std::streambuf
{
  public:
    bytes_buf(char *p, size_t n, bool mapped) : p_(p), n_(n), mapped_(mapped) { show(0, 0); }
    bool overran() const { return overran_; }

  protected:
    int_type underflow() override
    {
        if (gptr() < egptr())
            return traits_type::to_int_type(*gptr());
        if (eback() != zero_ && egptr() < p_ + n_) {
            show((size_t)(egptr() - p_), (size_t)(egptr() - p_));
            return traits_type::to_int_type(*gptr());
        }
        if (zeros_ >= (1u << 20))
            return traits_type::eof();
        overran_ = true;
        zeros_ += sizeof zero_;
        leave();
        setg(zero_, zero_, zero_ + sizeof zero_);
        return 0;
    }
    pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode) override
    {
        off_type at = dir == std::ios_base::beg   ? off
                      : dir == std::ios_base::end ? (off_type)n_ + off
                                                  : position() + off;
        return seekpos(at, std::ios_base::in);
    }
    pos_type seekpos(pos_type at, std::ios_base::openmode) override
    {
        if (at < 0 || at > (off_type)n_) {
            overran_ = true;
            return pos_type(off_type(-1));
        }
        show((size_t)(off_type)at / WINDOW * WINDOW, (size_t)(off_type)at);
        return at;
    }

  private:
    static constexpr size_t WINDOW = 8u << 20;
    off_type position() const { return eback() == zero_ ? (off_type)n_ : (off_type)(gptr() - p_); }
    // The window from byte `from`, read on from `at`.
    void show(size_t from, size_t at)
    {
        if (eback() != p_ + from)
            leave();
        setg(p_ + from, p_ + at, p_ + std::min(n_, from + WINDOW));
    }
    void leave()
    {
        if (mapped_ && eback() && eback() != zero_) {
            const uintptr_t page = (uintptr_t)sysconf(_SC_PAGESIZE);
            const uintptr_t lo = (uintptr_t)eback() / page * page;
            madvise((void *)lo, (uintptr_t)egptr() - lo, MADV_DONTNEED);
        }
    }
    char *p_;
    size_t n_;
    bool mapped_;
    char zero_[4096] = {};
    size_t zeros_ = 0;
    bool overran_ = false;
};

// A file's bytes: mapped (a regular file: only the pages a read touches
// come into memory, those of the grid read and the others' headers), else
// read whole (a pipe).
class file_bytes
{
  public:
    explicit file_bytes(const std::string &path)
    {
        const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
        if (fd < 0)
            throw std::runtime_error(std::strerror(errno));
        struct stat st;
        if (fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) {
            void *m = mmap(nullptr, (size_t)st.st_size, PROT_READ, MAP_PRIVATE, fd, 0);
            if (m != MAP_FAILED) {
                map_ = (char *)m, n_ = (size_t)st.st_size;
                close(fd);
                return;
            }
        }
        char buf[1 << 16];
        ssize_t r;
        while ((r = read(fd, buf, sizeof buf)) > 0 || (r < 0 && errno == EINTR))
            if (r > 0)
                copy_.append(buf, (size_t)r);
        close(fd);
        if (r < 0)
            throw std::runtime_error("read error");
        n_ = copy_.size();
    }
    ~file_bytes()
    {
        if (map_)
            munmap(map_, n_);
    }
    file_bytes(const file_bytes &) = delete;
    file_bytes &operator=(const file_bytes &) = delete;
    char *data() { return map_ ? map_ : copy_.data(); }
    size_t size() const { return n_; }
    bool mapped() const { return map_ != nullptr; }

  private:
    char *map_ = nullptr;
    std::string copy_;
    size_t n_ = 0;
};

// A VDB archive read a grid at a time (io::Stream reads every grid at
// once): its header, then each grid's descriptor, metadata and transform,
// and a grid's topology and voxels only when asked, so a file's other grids
// cost nothing and a grid too large is refused from its topology, before
// its voxels are read.  A file io::File wrote says where each grid ends and
// the scan skips over the rest; in one without those offsets (io::Stream
// writes so) the scan reads each grid's topology to find where its voxels
// end, and skips them.
class archive : public openvdb::io::Archive
{
  public:
    struct entry {
        openvdb::io::GridDescriptor gd;
        openvdb::GridBase::Ptr head; // metadata and transform, an empty tree
        std::streamoff at;           // where the grid starts
    };
    std::vector<entry> grids;

    archive(std::istream &is, std::streamoff size) : is_(is)
    {
        readHeader(is);
        file_meta_ = std::make_shared<openvdb::io::StreamMetadata>();
        openvdb::io::setStreamMetadataPtr(is, file_meta_, /*transfer=*/false);
        openvdb::io::setVersion(is, libraryVersion(), fileVersion());
        openvdb::io::setDataCompression(is, compression());
        openvdb::MetaMap().readMeta(is);
        const int32_t count = readGridCount(is);
        if (count < 0 || count > 1 << 20)
            throw std::runtime_error("the file is damaged (a grid count of " +
                                     std::to_string(count) + ")");
        for (int32_t i = 0; i < count && is.good(); i++) {
            entry e;
            e.head = e.gd.read(is);
            if (!e.head)
                throw std::runtime_error("the file is damaged (a grid of no type)");
            e.at = is.tellg();
            const bool ends =
                inputHasGridOffsets() && e.gd.getEndPos() > e.at && e.gd.getEndPos() <= size;
            if (ends || e.gd.isInstance()) {
                read_head(*e.head);
                if (ends)
                    is.seekg(e.gd.getEndPos());
            } else { // the only way past it: its topology, its voxels skipped
                e.head = openvdb::GridBase::createGrid(e.gd.gridType());
                e.head->setSaveFloatAsHalf(e.gd.saveFloatAsHalf());
                read_head(*e.head);
                e.head->readTopology(is);
                e.head->readBuffers(is, openvdb::CoordBBox()); // (clipped to nothing)
            }
            openvdb::io::setStreamMetadataPtr(is, file_meta_, false);
            grids.push_back(e);
        }
    }

    // Grid i whole: its topology, then, unless check (given the grid with
    // its topology only) says no, its voxels.  NULL when check said no.
    openvdb::GridBase::Ptr read(size_t i,
                                const std::function<bool(const openvdb::GridBase &)> &check)
    {
        const entry &e = grids.at(i);
        openvdb::GridBase::Ptr g;
        if (e.gd.isInstance()) { // its tree is its parent's, which comes before it
            size_t p = 0;
            while (p < i && grids[p].gd.uniqueName() != e.gd.instanceParentName())
                p++;
            if (p == i)
                throw std::runtime_error("the file is damaged (an instance of no grid before it)");
            openvdb::GridBase::Ptr parent = read(p, check);
            if (!parent)
                return nullptr;
            g = e.head->copyGridWithNewTree();
            g->setTree(parent->baseTreePtr());
            return g;
        }
        is_.seekg(e.at);
        g = read_whole(e, &check);
        openvdb::io::setStreamMetadataPtr(is_, file_meta_, false);
        return g;
    }

  private:
    // What Archive::readGrid does (Archive.cc's doReadGrid), in two: the
    // grid's compression, metadata and transform, each stream metadata of
    // it tagged on the stream as there ...
    void read_head(openvdb::GridBase &g)
    {
        readGridCompression(is_);
        grid_meta_ = std::make_shared<openvdb::io::StreamMetadata>(*file_meta_);
        grid_meta_->setHalfFloat(g.saveFloatAsHalf());
        openvdb::io::setStreamMetadataPtr(is_, grid_meta_, /*transfer=*/false);
        openvdb::io::setGridClass(is_, openvdb::GRID_UNKNOWN);
        openvdb::io::setGridBackgroundValuePtr(is_, nullptr);
        g.readMeta(is_);
        grid_meta_->gridMetadata() = static_cast<openvdb::MetaMap &>(g);
        openvdb::io::setGridClass(is_, g.getGridClass());
        grid_meta_->setLeaf(0);
        if (g[openvdb::GridBase::META_FILE_DELAYED_LOAD])
            g.removeMeta(openvdb::GridBase::META_FILE_DELAYED_LOAD);
        g.readTransform(is_);
    }
    // ... then its topology and its voxels (the stream at the grid's start).
    openvdb::GridBase::Ptr read_whole(const entry &e,
                                      const std::function<bool(const openvdb::GridBase &)> *check)
    {
        openvdb::GridBase::Ptr g = openvdb::GridBase::createGrid(e.gd.gridType());
        g->setSaveFloatAsHalf(e.gd.saveFloatAsHalf());
        read_head(*g);
        g->readTopology(is_);
        if (check && *check && !(*check)(*g))
            return nullptr;
        g->readBuffers(is_);
        return g;
    }
    std::istream &is_;
    openvdb::io::StreamMetadata::Ptr file_meta_, grid_meta_;
};

// The transform: a scale per axis and a translation, nothing else; its
// matrix into m.
nb_status check_transform(const openvdb::GridBase &grid, const std::string &p, const char *name,
                          openvdb::Mat4d *m, nb_err *err)
{
    const openvdb::math::Transform &xf = grid.transform();
    if (!xf.isLinear())
        return fail(err, NB_ERR_UNSUPPORTED,
                    p + ": grid '" + name + "' has a non-linear (frustum) transform");
    *m = xf.baseMap()->getAffineMap()->getMat4();
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++)
            if (r != c && (*m)(r, c) != 0.0)
                return fail(err, NB_ERR_UNSUPPORTED,
                            p + ": grid '" + name +
                                "' is rotated or sheared (its transform "
                                "is not a scale and a translation); nimbus's boxes are "
                                "axis-aligned");
    for (int a = 0; a < 3; a++)
        if (!((*m)(a, a) > 0) || !std::isfinite((*m)(a, a)) || !std::isfinite((*m)(3, a)))
            return fail(err, NB_ERR_UNSUPPORTED,
                        p + ": grid '" + name + "' has a mirrored, zero or infinite scale");
    return NB_OK;
}

// The voxels of the box bb densified into data (n texels a side, lower
// corner lo): as they are, or downsampled over the same box (downsample.h).
void densify(const openvdb::FloatGrid &grid, const openvdb::CoordBBox &bb, const long long lo[3],
             const long long n[3], int K, float *data)
{
    if (K == 1) {
        openvdb::tools::Dense<float, openvdb::tools::LayoutXYZ> dense(bb, data);
        openvdb::tools::copyToDense(grid, dense);
        return;
    }
    auto acc = grid.getConstAccessor();
    const long long full[3] = { bb.dim()[0], bb.dim()[1], bb.dim()[2] };
    for (long long z = 0; z < n[2]; z++)
        for (long long y = 0; y < n[1]; y++)
            for (long long x = 0; x < n[0]; x++) {
                long long c0[3], c1[3];
                const long long t[3] = { x, y, z };
                for (int a = 0; a < 3; a++)
                    nb_downsample_cells(t[a], full[a], n[a], &c0[a], &c1[a]);
                double sum = 0;
                for (long long k = c0[2]; k <= c1[2]; k++)
                    for (long long j = c0[1]; j <= c1[1]; j++) {
                        const double wzy = nb_downsample_weight(z, k, full[2], n[2]) *
                                           nb_downsample_weight(y, j, full[1], n[1]);
                        for (long long i = c0[0]; i <= c1[0]; i++)
                            sum += wzy * nb_downsample_weight(x, i, full[0], n[0]) *
                                   acc.getValue(openvdb::Coord((int)(lo[0] + i), (int)(lo[1] + j),
                                                               (int)(lo[2] + k)));
                    }
                data[(size_t)((z * n[1] + y) * n[0] + x)] = (float)sum;
            }
}

// fn(box) for each of the grid's leaves holding a non-zero value (with
// `values` false, its topology only: every leaf) and each of its tiles with
// a non-zero value: where its density may be.
template <typename G, typename F> void each_occupied(const G &grid, bool values, const F &fn)
{
    for (auto leaf = grid.tree().cbeginLeaf(); leaf; ++leaf) {
        bool any = !values;
        for (openvdb::Index i = 0; i < G::TreeType::LeafNodeType::SIZE && !any; i++)
            any = leaf->getValue(i) != 0;
        if (any)
            fn(leaf->getNodeBoundingBox());
    }
    auto tile = grid.tree().cbeginValueAll();
    tile.setMaxDepth(G::TreeType::ValueAllCIter::LEAF_DEPTH - 1); // tiles, not voxels
    for (; tile; ++tile)
        if (*tile != 0) {
            openvdb::CoordBBox b;
            tile.getBoundingBox(b);
            fn(b);
        }
}

// The grid's own occupancy: its leaves with a non-zero value (active or
// not) and its tiles with one, as texel boxes of the dense grid of the box
// bb (lower corner lo), into out->boxes (NULL when it cannot be had).
void leaf_boxes(const openvdb::FloatGrid &grid, const openvdb::CoordBBox &bb, const long long lo[3],
                const nb_vdb_request *rq, nb_vdb_grid *out)
{
    std::vector<int> boxes;
    auto add = [&](const openvdb::CoordBBox &b) {
        openvdb::CoordBBox c = b;
        c.intersect(bb);
        if (c.empty())
            return;
        for (int a = 0; a < 3; a++)
            boxes.push_back(c.min()[a] - (int)lo[a]);
        for (int a = 0; a < 3; a++)
            boxes.push_back(c.max()[a] - (int)lo[a]);
    };
    each_occupied(grid, true, add);
    out->boxes = (int *)rq->alloc((boxes.size() + 1) * sizeof(int));
    if (out->boxes) {
        std::memcpy(out->boxes, boxes.data(), boxes.size() * sizeof(int));
        out->nboxes = (long)(boxes.size() / 6);
    }
}

// The values times scale, and their range into out.
void scale_values(float *data, size_t count, double scale, nb_vdb_grid *out)
{
    float vmin = INFINITY, vmax = -INFINITY;
    for (size_t i = 0; i < count; i++) {
        float v = (float)(data[i] * scale);
        data[i] = v;
        vmin = v < vmin ? v : vmin;
        vmax = v > vmax ? v : vmax;
    }
    out->vmin = vmin, out->vmax = vmax;
}

// The active box bb at a downsample of K into out (lo, full, n): whether
// nimbus has room for its texels (rq->max_bytes with the reader's tree:
// out->tree, out->voxel; its sides and count).
bool size_fits(const openvdb::CoordBBox &bb, const nb_vdb_request *rq, nb_vdb_grid *out)
{
    const int K = rq->downsample > 1 ? rq->downsample : 1;
    double texels = 1;
    bool sides = true;
    for (int a = 0; a < 3; a++) {
        out->lo[a] = bb.min()[a];
        out->full[a] = (long long)bb.max()[a] - bb.min()[a] + 1;
        const long long n = nb_downsample_n(out->full[a], K);
        out->n[a] = (int)std::min<long long>(n, 1 << 30);
        texels *= (double)n;
        sides = sides && n <= NB_GRID_SIDE_MAX;
    }
    return sides && texels <= (double)NB_GRID_TEXELS_MAX &&
           nb_vdb_bytes(out->n, out->voxel, 0, 0, out->tree, rq->light_paths, rq->light_dir) <=
               rq->max_bytes;
}

// OpenVDB's root node tiles 4096 voxels a side from a multiple of 4096: a
// voxel within 4096 of 2^31 makes copyToDense's loops overflow (one written
// at 2147483000 crashed it), so indices are kept to +-2^30.
nb_status check_index(const openvdb::CoordBBox &bb, const std::string &p, const char *name,
                      nb_err *err)
{
    for (int a = 0; a < 3; a++)
        if (bb.min()[a] < -NB_VDB_INDEX_MAX || bb.max()[a] > NB_VDB_INDEX_MAX) {
            const int far = bb.max()[a] > NB_VDB_INDEX_MAX ? bb.max()[a] : bb.min()[a];
            return fail(err, NB_ERR_UNSUPPORTED,
                        p + ": grid '" + name + "' has an active voxel at index " +
                            std::to_string(far) + " (axis " + "xyz"[a] + "), past +-" +
                            std::to_string(NB_VDB_INDEX_MAX) +
                            ": OpenVDB cannot copy voxels out that far");
        }
    return NB_OK;
}

// The occupancy bricks (occupancy.h) of the voxels of bb (n texels a side)
// that may hold density: a grid's leaves (with its topology only: every
// leaf; with its values: those holding a non-zero value) and its tiles with
// a non-zero value.
template <typename G>
std::vector<uint8_t> brick_mask(const G &grid, const openvdb::CoordBBox &bb, const int n[3],
                                const int onb[3], bool values)
{
    std::vector<uint8_t> occ((size_t)onb[0] * onb[1] * onb[2]);
    auto mark = [&](const openvdb::CoordBBox &b) {
        openvdb::CoordBBox c = b;
        c.intersect(bb);
        if (c.empty())
            return;
        int lo[3], hi[3];
        for (int a = 0; a < 3; a++)
            lo[a] = c.min()[a] - bb.min()[a], hi[a] = c.max()[a] - bb.min()[a];
        nb_occ_mark(occ.data(), n, onb, lo, hi);
    };
    each_occupied(grid, values, mark);
    return occ;
}

// The texels stored for the bricks of mask: (marked + 1) (B + 1)^3.
double bricks_stored(const std::vector<uint8_t> &mask)
{
    const double e = (1 << NB_OCC_SHIFT) + 1;
    return (double)(std::count(mask.begin(), mask.end(), 1) + 1) * e * e * e;
}

// Whether grid g, its topology only, fits as bricks.
bool bricks_fit(const openvdb::GridBase &g, const openvdb::CoordBBox &bb, const nb_vdb_request *rq,
                const nb_vdb_grid *out)
{
    const int *n = out->n;
    int onb[3];
    double bricks = 1;
    for (int a = 0; a < 3; a++) {
        if (n[a] > NB_GRID_SIDE_MAX)
            return false;
        bricks *= onb[a] = nb_occ_bricks(n[a]);
    }
    if (nb_vdb_bytes(n, out->voxel, 0, bricks, 0, 1u << NB_LIGHT_MARCH, NULL) > rq->max_bytes)
        return false; // the table alone
    std::vector<uint8_t> mask;
    if (g.isType<openvdb::FloatGrid>())
        mask = brick_mask(static_cast<const openvdb::FloatGrid &>(g), bb, n, onb, false);
    else if (g.isType<openvdb::DoubleGrid>())
        mask = brick_mask(static_cast<const openvdb::DoubleGrid &>(g), bb, n, onb, false);
    else
        return false;
    const double stored = bricks_stored(mask);
    return stored < 2147483647.0 - NB_VDB_PAD &&
           nb_vdb_bytes(n, out->voxel, stored, (double)mask.size(), out->tree, rq->light_paths,
                        rq->light_dir) <= rq->max_bytes;
}

// The grid's voxels over bb as bricks (kernel.h's bricked layout) into out:
// the bricks its values occupy, each with its upper faces (clamped to the
// grid), the others brick 0 (zeros).
nb_status densify_bricks(const openvdb::FloatGrid &grid, const openvdb::CoordBBox &bb,
                         const nb_vdb_request *rq, const std::string &p, nb_vdb_grid *out,
                         nb_err *err)
{
    int onb[3];
    for (int a = 0; a < 3; a++)
        onb[a] = nb_occ_bricks(out->n[a]);
    const std::vector<uint8_t> mask = brick_mask(grid, bb, out->n, onb, true);
    const double stored = bricks_stored(mask);
    if (!(stored < 2147483647.0 - NB_VDB_PAD) ||
        nb_vdb_bytes(out->n, out->voxel, stored, (double)mask.size(), out->tree, rq->light_paths,
                     rq->light_dir) > rq->max_bytes)
        return NB_ERR_NOMEM;
    const long B = 1 << NB_OCC_SHIFT, e = B + 1, e3 = e * e * e;
    if (rq->densifying)
        rq->densifying(rq->ctx, stored);
    out->table = (uint32_t *)rq->alloc(mask.size() * sizeof(uint32_t) + 1);
    out->data = (float *)rq->alloc((size_t)stored * sizeof(float) + NB_VDB_PAD);
    if (!out->table || !out->data)
        return fail(err, NB_ERR_NOMEM, p + ": out of memory for the grid's bricks");
    out->stored = (long long)stored;
    std::memset(out->data, 0, (size_t)e3 * sizeof(float));
    std::memset((char *)out->data + (size_t)stored * sizeof(float), 0, NB_VDB_PAD);
    auto acc = grid.getConstAccessor();
    long next = 1;
    for (int bz = 0; bz < onb[2]; bz++)
        for (int by = 0; by < onb[1]; by++)
            for (int bx = 0; bx < onb[0]; bx++) {
                const size_t b = bx + (size_t)onb[0] * (by + (size_t)onb[1] * bz);
                if (!mask[b]) {
                    out->table[b] = 0;
                    continue;
                }
                const size_t base = (size_t)(next++ * e3);
                out->table[b] = (uint32_t)base;
                float *d = out->data + base;
                for (long z = 0; z < e; z++)
                    for (long y = 0; y < e; y++)
                        for (long x = 0; x < e; x++) {
                            const long t[3] = { bx * B + x, by * B + y, bz * B + z };
                            int c[3];
                            for (int a = 0; a < 3; a++)
                                c[a] = (int)(bb.min()[a] + std::min<long>(t[a], out->n[a] - 1));
                            *d++ = acc.getValue(openvdb::Coord(c[0], c[1], c[2]));
                        }
            }
    return NB_OK;
}

// What nimbus convert writes back of grid head, read at a downsample of K
// with texel 0 at voxel out->lo.
void keep_source(const openvdb::GridBase &head, int K, nb_vdb_grid *out)
{
    nb_vdb_source *s = &out->source;
    std::snprintf(s->grid, sizeof s->grid, "%s", head.getName().c_str());
    s->half = head.saveFloatAsHalf();
    s->has_index = K == 1;
    for (int a = 0; a < 3; a++)
        s->lo[a] = out->lo[a];
    std::ostringstream os;
    user_meta(head).writeMeta(os);
    const std::string b = os.str();
    s->nmeta = b.size() <= sizeof s->meta ? (int)b.size() : -1;
    if (s->nmeta > 0)
        std::memcpy(s->meta, b.data(), b.size());
}

nb_status read_file(const char *path, const nb_vdb_request *rq, nb_vdb_grid *out, nb_err *err)
{
    init();
    const std::string p(path);
    nb_status st = NB_OK;
    file_bytes bytes(p);
    bytes_buf mem(bytes.data(), bytes.size(), bytes.mapped());
    std::istream in(&mem);
    // OpenVDB warns about damaged files on std::cerr; the status says it
    std::ostringstream quiet;
    struct restore {
        std::streambuf *old;
        ~restore() { std::cerr.rdbuf(old); }
    } keep{ std::cerr.rdbuf(quiet.rdbuf()) };
    archive ar(in, (std::streamoff)bytes.size());
    const auto intact = [&] { // a file that runs out (truncated) is refused
        if (mem.overran() || !in.good())
            throw std::runtime_error("the file is truncated or damaged");
    };
    intact();
    heads grids;
    for (const archive::entry &e : ar.grids)
        grids.push_back(e.head);
    if (rq->list)
        list_into(
            grids,
            [&](size_t i, const std::function<bool(const openvdb::GridBase &)> &check) {
                openvdb::GridBase::Ptr g = ar.read(i, check);
                intact();
                return g;
            },
            rq, out->listing, sizeof out->listing);
    const long pick_at = pick(grids, rq->grid, p, &st, err);
    if (pick_at < 0)
        return st;
    const openvdb::GridBase &head = *grids[(size_t)pick_at];
    std::snprintf(out->grid, sizeof out->grid, "%s", head.getName().c_str());
    const bool level_set = head.getGridClass() == openvdb::GRID_LEVEL_SET;
    if (level_set && !rq->level_set_fog)
        return fail(err, NB_ERR_UNSUPPORTED,
                    p + ": grid '" + out->grid +
                        "' is a level set (a distance to a surface, not a density): "
                        "--level-set fog reads it as a fog volume (1 inside, fading to 0 "
                        "across the narrow band: OpenVDB's sdfToFogVolume)");
    openvdb::Mat4d m;
    if ((st = check_transform(head, p, out->grid, &m, err)) != NB_OK)
        return st;
    // its topology, then its voxels only if nimbus has room for its box,
    // dense or as bricks
    bool fits = true, bricked = false;
    nb_status far = NB_OK;
    openvdb::GridBase::Ptr whole = ar.read((size_t)pick_at, [&](const openvdb::GridBase &g) {
        const openvdb::CoordBBox active = g.evalActiveVoxelBoundingBox(), bb = read_box(g, active);
        if (bb.empty())
            return true;
        if ((far = check_index(active, p, out->grid, err)) != NB_OK)
            return false;
        out->tree = tree_bytes(g);
        const openvdb::Vec3d vs = g.voxelSize();
        for (int a = 0; a < 3; a++)
            out->voxel[a] = vs[a];
        const bool dense = size_fits(bb, rq, out);
        bricked = rq->downsample <= 1 && (rq->bricks || !dense) && bricks_fit(g, bb, rq, out);
        return fits = dense || bricked;
    });
    intact();
    if (far != NB_OK)
        return far;
    if (!fits)
        return NB_ERR_NOMEM; // vdb.c says how much, and the way out
    openvdb::FloatGrid::Ptr grid = as_float(whole);
    whole.reset();
    if (level_set) // (the fog's active box lies within the band's)
        openvdb::tools::sdfToFogVolume(*grid);
    const openvdb::CoordBBox active = grid->evalActiveVoxelBoundingBox(),
                             bb = read_box(*grid, active);
    out->active = (long long)grid->activeVoxelCount();
    if (bb.empty())
        return fail(err, NB_ERR_FORMAT,
                    p + ": grid '" + out->grid + "' is empty (no active voxel)");
    if ((st = check_index(active, p, out->grid, err)) != NB_OK)
        return st;
    if (!size_fits(bb, rq, out) && !bricked)
        return NB_ERR_NOMEM;
    const int K = rq->downsample > 1 ? rq->downsample : 1;
    const long long n[3] = { out->n[0], out->n[1], out->n[2] }, *lo = out->lo;
    const double texels = (double)n[0] * n[1] * n[2];
    for (int a = 0; a < 3; a++) {
        // cells: index lo - 1/2 .. lo + full - 1/2, downsampled or not
        out->bmin[a] = m(3, a) + m(a, a) * ((double)lo[a] - 0.5);
        out->bmax[a] = m(3, a) + m(a, a) * ((double)lo[a] + (double)out->full[a] - 0.5);
        if (!std::isfinite(out->bmin[a]) || !std::isfinite(out->bmax[a]) ||
            !std::isfinite(out->bmax[a] - out->bmin[a]) || !(out->bmax[a] > out->bmin[a]))
            return fail(err, NB_ERR_UNSUPPORTED,
                        p + ": grid '" + out->grid +
                            "': its transform puts the box out of range (not finite: "
                            "voxel size times index past 1e308)");
    }
    keep_source(head, K, out);
    if (bricked) {
        if ((st = densify_bricks(*grid, bb, rq, p, out, err)) != NB_OK)
            return st;
        scale_values(out->data, (size_t)out->stored, rq->density_scale, out);
        return NB_OK;
    }
    if (rq->densifying)
        rq->densifying(rq->ctx, texels);
    const size_t count = (size_t)texels;
    // out's from here on: freed by nb_vdb_read if OpenVDB throws
    float *data = out->data = (float *)rq->alloc(count * sizeof(float) + NB_VDB_PAD);
    if (!data)
        return fail(err, NB_ERR_NOMEM, p + ": out of memory for the dense grid");
    std::memset((char *)data + count * sizeof(float), 0, NB_VDB_PAD);
    densify(*grid, bb, lo, n, K, data);
    if (K == 1 && grid->background() == 0.0f)
        leaf_boxes(*grid, bb, lo, rq, out);
    scale_values(data, count, rq->density_scale, out);
    return NB_OK;
}

nb_status write_file(const char *tmp, const char *path, const nb_vdb_source *src, const int n[3],
                     const float *data, const double bmin[3], const double bmax[3], nb_err *err)
{
    init();
    openvdb::FloatGrid::Ptr grid = openvdb::FloatGrid::create(0.0f);
    // texel 0 at voxel lo (the source's index, or 0), its centre at bmin + h / 2
    openvdb::Coord lo(0, 0, 0);
    if (src && src->has_index)
        for (int a = 0; a < 3; a++)
            lo[a] = (int)std::max<long long>(-NB_VDB_INDEX_MAX,
                                             std::min<long long>(src->lo[a], NB_VDB_INDEX_MAX));
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    for (int a = 0; a < 3; a++) {
        const double h = (bmax[a] - bmin[a]) / n[a];
        m(a, a) = h;
        m(3, a) = bmin[a] + 0.5 * h - h * lo[a];
    }
    grid->setTransform(openvdb::math::Transform::createLinearTransform(m));
    if (src && src->nmeta > 0) { // the source's own metadata first: what follows is nimbus's
        std::istringstream is(std::string((const char *)src->meta,
                                          (size_t)std::min<int>(src->nmeta, NB_VDB_META_MAX)));
        openvdb::MetaMap meta;
        meta.readMeta(is);
        for (auto it = meta.beginMeta(); it != meta.endMeta(); ++it)
            if (it->second)
                grid->insertMeta(it->first, *it->second);
    }
    grid->setName(src && src->grid[0] ? std::string(src->grid, strnlen(src->grid, sizeof src->grid))
                                      : "density");
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    grid->setSaveFloatAsHalf(src && src->half);
    const openvdb::CoordBBox bb(lo, lo.offsetBy(n[0] - 1, n[1] - 1, n[2] - 1));
    openvdb::tools::Dense<const float, openvdb::tools::LayoutXYZ> dense(bb, data);
    // zeros become the background, inactive: only the occupied voxels are
    // active (what other tools skip empty space by); the box, margins of
    // zeros included, is in the metadata, and reads back as it was
    openvdb::tools::copyFromDense(dense, *grid, 0.0f);
    grid->insertMeta("nimbus_index_min", openvdb::Vec3IMetadata(bb.min().asVec3i()));
    grid->insertMeta("nimbus_index_max", openvdb::Vec3IMetadata(bb.max().asVec3i()));
    // Through a stream of ours whose every failure throws: io::File does not
    // report a failed write (a full disk left a truncated file, exit 0).
    // io::File reads what io::Stream writes.
    std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
    if (!os)
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: " + std::strerror(errno));
    os.exceptions(std::ios::failbit | std::ios::badbit);
    try {
        openvdb::io::Stream stream(os);
        stream.setCompression(openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK);
        stream.write({ grid });
        os.flush();
        os.close();
    } catch (const std::ios::failure &) {
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: " + std::strerror(errno));
    }
    return NB_OK;
}

// The test suite's odd files (nimbus_test.h: nb_vdb_write_odd).
void write_odd(const char *path, int what)
{
    init();
    openvdb::GridPtrVec grids;
    auto fog = [](const char *name, float v) {
        openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.0f);
        g->setName(name);
        g->fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(3)), v, true);
        return g;
    };
    // n^3 voxels of values in 0.01 .. 1, each different: a leaf each 8^3
    auto noise = [](const char *name, int n = 160) {
        std::vector<float> v((size_t)n * n * n);
        uint32_t h = 12345;
        for (float &x : v) {
            h = h * 1664525u + 1013904223u;
            x = 0.01f + 0.99f * (float)(h >> 8) / (float)(1u << 24);
        }
        openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.0f);
        g->setName(name);
        const openvdb::tools::Dense<const float, openvdb::tools::LayoutXYZ> dense(
            openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(n - 1)), v.data());
        openvdb::tools::copyFromDense(dense, *g, 0.0f);
        return g;
    };
    // a density grid with 0.5 at each of the voxels
    auto voxels = [](std::initializer_list<openvdb::Coord> at) {
        openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.0f);
        g->setName("density");
        for (const openvdb::Coord &c : at)
            g->tree().setValue(c, 0.5f);
        return g;
    };
    switch (what) {
    case NB_VDB_ODD_NO_FLOAT: {
        openvdb::Int32Grid::Ptr g = openvdb::Int32Grid::create(0);
        g->setName("labels");
        g->fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(3)), 7, true);
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_EMPTY:
        grids.push_back(fog("density", 0.0f));
        grids.back()->clear();
        break;
    case NB_VDB_ODD_ROTATED: {
        openvdb::FloatGrid::Ptr g = fog("density", 0.5f);
        openvdb::math::Transform::Ptr xf = openvdb::math::Transform::createLinearTransform(0.1);
        xf->postRotate(0.3, openvdb::math::Y_AXIS);
        g->setTransform(xf);
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_NAN: grids.push_back(fog("density", NAN)); break;
    case NB_VDB_ODD_NEGATIVE: grids.push_back(fog("density", -0.5f)); break;
    case NB_VDB_ODD_INF: grids.push_back(fog("density", INFINITY)); break;
    case NB_VDB_ODD_TWO_DENSITIES:
        grids.push_back(fog("density", 0.25f));
        grids.push_back(fog("density", 0.75f));
        break;
    case NB_VDB_ODD_HUGE_BOX: {
        openvdb::FloatGrid::Ptr g = openvdb::FloatGrid::create(0.0f);
        g->setName("density");
        g->fill(openvdb::CoordBBox(openvdb::Coord(1000), openvdb::Coord(1003)), 0.5f, true);
        g->setTransform(openvdb::math::Transform::createLinearTransform(1e306));
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_FAR_APART:
        grids.push_back(voxels({ openvdb::Coord(0), openvdb::Coord(NB_VDB_INDEX_MAX, 0, 0) }));
        break;
    case NB_VDB_ODD_LEVEL_SET: {
        openvdb::FloatGrid::Ptr g =
            openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(1.0f, openvdb::Vec3f(0), 0.1f);
        g->setName("surface");
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_DOUBLE: {
        openvdb::DoubleGrid::Ptr g = openvdb::DoubleGrid::create(0.0);
        g->setName("density");
        g->fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(3)), 0.5, true);
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_HALF: {
        openvdb::FloatGrid::Ptr g = fog("density", 0.5f);
        g->setSaveFloatAsHalf(true);
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_PAST_BOX_MAX: {
        openvdb::FloatGrid::Ptr g = fog("density", 0.5f);
        g->setTransform(openvdb::math::Transform::createLinearTransform(1e30));
        grids.push_back(g);
        break;
    }
    case NB_VDB_ODD_AT_EDGE: grids.push_back(voxels({ openvdb::Coord(2147483000, 0, 0) })); break;
    case NB_VDB_ODD_BIG_EXTRAS:
    case NB_VDB_ODD_BIG_EXTRAS_STREAM: {
        openvdb::FloatGrid::Ptr d = openvdb::FloatGrid::create(0.0f);
        d->setName("density");
        d->fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(7)), 0.5f, true);
        grids.push_back(d);
        for (const char *name : { "heat", "temperature", "flame" })
            grids.push_back(noise(name));
        if (what == NB_VDB_ODD_BIG_EXTRAS_STREAM) {
            std::ofstream os(path, std::ios::binary | std::ios::trunc);
            openvdb::io::Stream(os).write(grids);
            return;
        }
        break;
    }
    case NB_VDB_ODD_BIG_DENSITY: grids.push_back(noise("density")); break;
    case NB_VDB_ODD_OFF_ORIGIN:
    case NB_VDB_ODD_KEEPSAKE: {
        openvdb::FloatGrid::Ptr g = noise("density", 12), h = openvdb::FloatGrid::create(0.0f);
        h->setName(what == NB_VDB_ODD_KEEPSAKE ? "smoke" : "density");
        if (what == NB_VDB_ODD_KEEPSAKE) {
            h->setSaveFloatAsHalf(true);
            h->setCreator("Houdini 20.0.547");
            h->insertMeta("frame", openvdb::Int32Metadata(42));
            h->insertMeta("units", openvdb::StringMetadata("meters"));
            h->insertMeta("wind", openvdb::Vec3DMetadata(openvdb::Vec3d(1.5, 0, -2)));
        }
        for (auto v = g->cbeginValueOn(); v; ++v)
            h->tree().setValue(v.getCoord().offsetBy(5, -3, 7), *v);
        openvdb::math::Transform::Ptr xf = openvdb::math::Transform::createLinearTransform(0.25);
        xf->postTranslate(openvdb::Vec3d(1, 2, -0.5));
        h->setTransform(xf);
        grids.push_back(h);
        break;
    }
    case NB_VDB_ODD_PLUME: {
        openvdb::FloatGrid::Ptr d = openvdb::FloatGrid::create(0.0f),
                                t = openvdb::FloatGrid::create(0.0f);
        openvdb::Vec3SGrid::Ptr vel = openvdb::Vec3SGrid::create();
        d->setName("density"), t->setName("temperature"), vel->setName("vel");
        auto da = d->getAccessor();
        auto ta = t->getAccessor();
        auto va = vel->getAccessor();
        for (int y = 0; y < 90; y++) { // a column widening as it rises
            const double r = 6 + 12 * y / 90.0;
            for (int z = 0; z < 40; z++)
                for (int x = 0; x < 40; x++) {
                    const double q = std::hypot(x - 19.5, z - 19.5) / r;
                    if (q > 1.1)
                        continue;
                    const openvdb::Coord c(200 + x, 10 + y, -60 + z);
                    // the fringe (q past 1): a solver's small negatives
                    da.setValue(c, q > 1 ? -1e-3f : (float)(2 * (1 - q * q) * (1 - 0.6 * y / 90)));
                    ta.setValue(c, (float)(300 + 900 * (1 - q)));
                    va.setValue(c, openvdb::Vec3s(0, 1, 0));
                }
        }
        for (openvdb::GridBase::Ptr g : { openvdb::GridBase::Ptr(d), openvdb::GridBase::Ptr(t),
                                          openvdb::GridBase::Ptr(vel) }) {
            g->setTransform(openvdb::math::Transform::createLinearTransform(0.48));
            g->setGridClass(openvdb::GRID_FOG_VOLUME);
            grids.push_back(g);
        }
        d->setSaveFloatAsHalf(true);
        break;
    }
    case NB_VDB_ODD_PYRO: {
        openvdb::FloatGrid::Ptr d = openvdb::FloatGrid::create(0.0f);
        d->setName("density");
        auto da = d->getAccessor();
        for (int z = 0; z < 48; z++)
            for (int y = 0; y < 48; y++)
                for (int x = 0; x < 48; x++) {
                    const double q = std::hypot(x - 23.5, y - 23.5, z - 23.5) / 24;
                    if (q < 1)
                        da.setValue(openvdb::Coord(x, y, z), (float)(80 * (1 - q)));
                }
        openvdb::math::Transform::Ptr xf = openvdb::math::Transform::createLinearTransform(0.004);
        xf->postTranslate(openvdb::Vec3d(0.3, 1.2, 0.1));
        d->setTransform(xf);
        grids.push_back(d);
        break;
    }
    case NB_VDB_ODD_SPARSE:
    case NB_VDB_ODD_SPARSE_HUGE: {
        openvdb::FloatGrid::Ptr d = openvdb::FloatGrid::create(0.0f);
        d->setName("density");
        auto da = d->getAccessor();
        const bool huge = what == NB_VDB_ODD_SPARSE_HUGE;
        const int r = huge ? 24 : 12;
        const openvdb::Coord at[3] = { openvdb::Coord(0),
                                       huge ? openvdb::Coord(1500, 40, 700)
                                            : openvdb::Coord(130, 90, 140),
                                       huge ? openvdb::Coord(800, 1900, 1200) : openvdb::Coord(0) };
        uint32_t h = 5;
        for (int c = 0; c < (huge ? 3 : 2); c++)
            for (int z = -r; z <= r; z++)
                for (int y = -r; y <= r; y++)
                    for (int x = -r; x <= r; x++) {
                        const double q = std::sqrt((double)(x * x + y * y + z * z)) / r;
                        h = h * 1664525u + 1013904223u;
                        if (q < 1)
                            da.setValue(at[c].offsetBy(x, y, z),
                                        (float)((1 - q) * (0.5 + (h >> 8) / (double)(1u << 25))));
                    }
        grids.push_back(d);
        break;
    }
    case NB_VDB_ODD_INSTANCE: {
        openvdb::FloatGrid::Ptr g = fog("smoke", 0.5f);
        openvdb::GridBase::Ptr d = g->copyGrid(); // the same tree
        d->setName("density");
        grids.push_back(g);
        grids.push_back(d);
        break;
    }
    case NB_VDB_ODD_TWO_FLOATS:
        grids.push_back(fog("smoke", 0.5f));
        grids.push_back(fog("heat", 0.25f));
        break;
    default: { // NB_VDB_ODD_NAMED: a float grid named smoke beside an int grid: smoke is taken
        openvdb::Int32Grid::Ptr g = openvdb::Int32Grid::create(0);
        g->setName("labels");
        grids.push_back(g);
        grids.push_back(fog("smoke", 0.5f));
    }
    }
    openvdb::io::File file(path);
    file.write(grids);
    file.close();
}

} // namespace

extern "C" nb_status nb_vdb_write_odd(const char *path, int what, nb_err *err)
{
    try {
        write_odd(path, what);
        return NB_OK;
    } catch (const std::exception &e) {
        return fail(err, NB_ERR_IO, std::string(path) + ": " + e.what());
    }
}

extern "C" nb_status nb_vdb_box_sample(const char *path, int n, const double (*p)[3], double *out,
                                       nb_err *err)
{
    try {
        init();
        openvdb::io::File f(path);
        f.open(false);
        const openvdb::GridPtrVecPtr grids = f.getGrids();
        f.close();
        for (const auto &g : *grids)
            if (g->isType<openvdb::FloatGrid>()) {
                const openvdb::FloatGrid::Ptr fg = openvdb::gridPtrCast<openvdb::FloatGrid>(g);
                openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> s(*fg);
                for (int i = 0; i < n; i++)
                    out[i] = s.wsSample(openvdb::Vec3d(p[i][0], p[i][1], p[i][2]));
                return NB_OK;
            }
        return fail(err, NB_ERR_FORMAT, std::string(path) + ": no float grid");
    } catch (const std::exception &e) {
        return fail(err, NB_ERR_IO, std::string(path) + ": " + e.what());
    }
}

extern "C" nb_status nb_vdb_read(const char *path, const nb_vdb_request *rq, nb_vdb_grid *out,
                                 nb_err *err)
{
    std::memset(out, 0, sizeof *out);
    try {
        return read_file(path, rq, out, err);
    } catch (const std::exception &e) {
        std::free(out->data);
        std::free(out->boxes);
        std::free(out->table);
        out->data = nullptr;
        out->boxes = nullptr;
        out->table = nullptr;
        return fail(err, NB_ERR_FORMAT, std::string(path) + ": cannot read: " + e.what());
    } catch (...) {
        std::free(out->data);
        std::free(out->boxes);
        std::free(out->table);
        out->data = nullptr;
        out->boxes = nullptr;
        out->table = nullptr;
        return fail(err, NB_ERR_FORMAT, std::string(path) + ": cannot read: unknown error");
    }
}

extern "C" nb_status nb_vdb_write(const char *tmp, const char *path, const nb_vdb_source *src,
                                  const int n[3], const float *data, const double bmin[3],
                                  const double bmax[3], nb_err *err)
{
    try {
        return write_file(tmp, path, src, n, data, bmin, bmax, err);
    } catch (const std::exception &e) {
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: " + e.what());
    } catch (...) {
        return fail(err, NB_ERR_IO, std::string(path) + ": cannot write: unknown error");
    }
}
