// Exclusive prefix sum of `data[0..len]` in blocks of 256 (Hillis–Steele in workgroup memory);
// `block_sums[b]` gets the total of block b. The host scans the block sums the same way and
// adds them back (`add_block_offsets`), level by level.
struct Scan {
    len: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> scan: Scan;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> block_sums: array<u32>;

var<workgroup> tile: array<u32, 256>;

@compute @workgroup_size(256)
fn scan_blocks(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let block = wg.x + wg.y * nwg.x;
    let i = block * 256u + lid;
    var v = 0u;
    if (i < scan.len) {
        v = data[i];
    }
    tile[lid] = v;
    workgroupBarrier();
    for (var offset = 1u; offset < 256u; offset = offset * 2u) {
        var add = 0u;
        if (lid >= offset) {
            add = tile[lid - offset];
        }
        workgroupBarrier();
        tile[lid] = tile[lid] + add;
        workgroupBarrier();
    }
    if (i < scan.len) {
        data[i] = tile[lid] - v;
    }
    if (lid == 255u) {
        block_sums[block] = tile[255];
    }
}

@compute @workgroup_size(256)
fn add_block_offsets(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let block = wg.x + wg.y * nwg.x;
    let i = block * 256u + lid;
    if (i < scan.len) {
        data[i] = data[i] + block_sums[block];
    }
}
