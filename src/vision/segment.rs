//! Depth-aware segmentation: which of the pixels that the palette accepts are the prop.
//!
//! Colour alone takes anything of the prop's colours for the prop: a grey wall behind a grey
//! prop, a red book on the shelf. The prop is one connected surface in depth, near where it
//! was a frame ago, of about its own size. So the accepted pixels are grouped by depth and the
//! prop's group kept:
//! 1. **Blocks** ([`BLOCK`] x [`BLOCK`] pixels): a block is on with at least
//!    [`MIN_BLOCK_PIXELS`] accepted pixels; its depth is the nearest accepted depth in it (the
//!    prop's surface where a block straddles its silhouette and the room behind).
//! 2. **Components**: on blocks with a depth join their 8 neighbours whose depth is within
//!    [`JOIN_M`] + [`JOIN_PER_M`] z (3.2 cm at 0.4 m); blocks without depth (IR shadow, dark patches) never join two components.
//! 3. **Choice**: with a prior (the filters' position), every component whose 3-D centroid lies
//!    within the prior's gate (the prop split by a finger stays whole; only the image of the
//!    gate's ball is searched, as the prop's surface lies within it); without one (the first
//!    frame, or after a loss), a component of plausible size (its metric area between an eighth
//!    and three times the prop's mean projected area, the mesh's surface over 4 for a convex
//!    body) within `max_range_m` with the smaller components within the prop's diameter of it
//!    (pieces a finger split off) that do not lie wholly in front of it (over
//!    [`FRONT_MARGIN_M`] nearer: fingers over the prop), the candidate of the largest component;
//!    [`segment_excluding`] leaves out the components within given gates first (the other
//!    props tracked from the same camera: a prop of similar colours and size is not taken for
//!    this one), and with a prior those within another's gate that lie nearer its centre
//!    than the prior's (a second prop brought near this one stays the other's).
//!
//!    On a shared camera, [`drop_rivals`] can run first, while acquiring: the depth
//!    components of the pixels that this prop's or another prop's palette accepts, where the
//!    pixels only the other palette accepts outnumber this one's by [`RIVAL_RATIO`], are the
//!    other prop (Spot's white body around the brown patches that a red-and-yellow sponge's
//!    palette also accepts) and are cleared from this prop's codes. Pixels both accept count
//!    for neither: a hand on this prop, which Spot's palette keeps (its orange is skin's),
//!    weighs against the whole prop, not against the part of it Spot's palette accepts too.
//!    Not while tracking: the tracked prop's window is its own.
//! 4. **Mask**: the chosen blocks' accepted pixels whose depth is missing or within the chosen
//!    components' depth range (2 cm before, 4 cm behind), and the accepted pixels of depthless
//!    blocks that touch a chosen block (one ring, so holes on the prop stay in the mask but a
//!    shadowed wall beside it does not).
//!
//! While acquiring, the tracker can also peel a refused candidate's mask ([`peel_front`]):
//! the depth layers in front of its largest one cleared (fingers of the prop's colours in one
//! component with it).
//!
//! Frames without depth keep the colour mask. Threading: pure functions over the caller's
//! buffers; [`SegmentScratch`] is reused across frames so nothing is allocated per frame.

use crate::camera::{full_window, window_rows, Intrinsics, Window};
use crate::math::Vec3;

/// Side of a block, pixels.
pub const BLOCK: usize = 4;
/// Accepted pixels that make a block on.
pub const MIN_BLOCK_PIXELS: u32 = 3;
/// Neighbouring blocks join when their depths differ by at most `JOIN_M + JOIN_PER_M * z`,
/// metres (3.2 cm at 0.4 m): a steeply turned surface stays one piece. A hand touching the prop
/// joins it; the occlusion test of the tracker removes it once the prop is tracked (a tighter
/// 1.2 cm split Spot's silhouette without keeping skin-coloured hands apart).
pub const JOIN_M: f32 = 0.02;
/// See [`JOIN_M`] (per metre of depth).
pub const JOIN_PER_M: f32 = 0.03;

/// A smaller component whose farthest block lies over this much nearer than the chosen
/// component's nearest is in front of the prop (a hand's fingers), not a piece of it, metres.
pub const FRONT_MARGIN_M: f32 = 0.01;

/// A depth component with this many times as many pixels that only another prop's palette
/// accepts as pixels this prop's accepts is that prop ([`drop_rivals`]). Above 1, so that a
/// component both palettes explain as well is left to the geometry of step 3.
pub const RIVAL_RATIO: f32 = 1.25;

/// What the prop is known to be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropExtent {
    /// Largest distance of the mesh from its centroid, metres.
    pub radius_m: f32,
    /// Mean projected area over all views, m^2 (surface area / 4 for a convex body).
    pub mean_area_m2: f32,
    /// Farthest distance from the camera at which a prop is acquired without a prior, metres.
    pub max_range_m: f32,
}

/// Where the prop is expected: the filters' prediction for this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Centroid, camera frame, metres.
    pub position: Vec3,
    /// Components whose centroid is farther than this are not the prop, metres.
    pub gate_m: f32,
}

/// Pixels added around a prior's [`Prior::window`].
pub const WINDOW_PAD: u32 = 2;

impl Prior {
    /// The window of a `k` image that this prior's gate can reach: the image of the ball of
    /// `gate_m` about `position` (the prop's visible surface lies within it when the prior is
    /// right), or the whole image when the ball reaches the camera plane. With a prior,
    /// [`segment_excluding`] looks only there, and the tracker classifies only there.
    pub fn window(&self, k: &Intrinsics) -> Window {
        k.ball_window(&self.position, self.gate_m, WINDOW_PAD)
            .unwrap_or_else(|| full_window(k.width, k.height))
    }
}

/// What the segmentation found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Segmented {
    /// Pixels kept as the prop.
    pub pixels: usize,
    /// Depth components of accepted pixels in the frame.
    pub components: usize,
    /// Components kept.
    pub chosen: usize,
    /// Accepted pixels dropped (other things of the prop's colours).
    pub dropped: usize,
    /// Centroid of the kept components, camera frame, metres (`None`: nothing kept).
    pub centroid: Option<Vec3>,
    /// Without a prior: the centroid of the candidate's largest component, the one the smaller
    /// pieces were gathered around (camera frame, metres).
    pub best: Option<Vec3>,
    /// Metric area of the kept components' blocks, m^2 (0 without depth).
    pub area_m2: f32,
}

/// Buffers reused across frames.
#[derive(Debug, Clone, Default)]
pub struct SegmentScratch {
    count: Vec<u32>,
    zmin: Vec<u16>,
    parent: Vec<u32>,
    keep: Vec<u8>,
    comps: Vec<Component>,
    label: Vec<u32>,
    roots: Vec<u32>,
    /// [`drop_rivals`]: per pixel, bit 0 this palette's, bit 1 another's.
    claims: Vec<u8>,
    /// [`drop_rivals`]: per component, pixels of this palette and of the others alone.
    tally: Vec<[u64; 2]>,
    /// [`peel_front`]: pixels per depth bin.
    hist: Vec<u64>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Component {
    pixels: u64,
    sx: f64,
    sy: f64,
    sz: f64,
    zmin: u16,
    zmax: u16,
    area_m2: f64,
    centroid: Vec3,
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[parent[i as usize] as usize];
        parent[i as usize] = p;
        i = p;
    }
    i
}

/// Narrows `codes` (class code per pixel of a `width x height` frame, 0: not the prop) to the
/// prop's depth component (module doc), with `depth` (same size, `scale` metres per unit, 0: no
/// measurement). With a prior, only its [`Prior::window`] is looked at and the codes outside
/// it are cleared (its counts, `dropped` included, are of that window). Returns what it found;
/// with no depth (`depth` empty) `codes` is unchanged.
#[allow(clippy::too_many_arguments)]
pub fn segment(
    codes: &mut [u8],
    depth: &[u16],
    scale: f32,
    intrinsics: &Intrinsics,
    prop: &PropExtent,
    prior: Option<&Prior>,
    scratch: &mut SegmentScratch,
) -> Segmented {
    segment_excluding(
        codes,
        depth,
        scale,
        intrinsics,
        prop,
        prior,
        &[],
        None,
        scratch,
    )
}

/// [`segment`], with the components whose 3-D centroid lies within any gate of `exclude`
/// (where other tracked props are) not chosen: without a prior none of them, with one those
/// nearer the gate's centre than the prior's. Without a prior, `near` (a refused candidate's
/// [`Segmented::best`] and a gate) keeps the choice to the components within its gate, the
/// one at its centre left out: the prop behind a hand of its colours that was taken first.
#[allow(clippy::too_many_arguments)]
pub fn segment_excluding(
    codes: &mut [u8],
    depth: &[u16],
    scale: f32,
    intrinsics: &Intrinsics,
    prop: &PropExtent,
    prior: Option<&Prior>,
    exclude: &[Prior],
    near: Option<&Prior>,
    scratch: &mut SegmentScratch,
) -> Segmented {
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    if depth.len() != w * h || codes.len() != w * h || scale.is_nan() || scale <= 0.0 {
        let accepted = codes.iter().filter(|&&k| k != 0).count();
        return Segmented {
            pixels: accepted,
            components: usize::from(accepted > 0),
            chosen: usize::from(accepted > 0),
            ..Default::default()
        };
    }
    let win = prior.map_or(full_window(intrinsics.width, intrinsics.height), |p| {
        p.window(intrinsics)
    });
    clear_outside(codes, w, h, win);
    let (bw, bh) = (w.div_ceil(BLOCK), h.div_ceil(BLOCK));
    block_stats(codes, depth, (w, h, win), bw, bh, scratch);
    let accepted: usize = scratch.count.iter().map(|&c| c as usize).sum();
    let n = label_components(bw, bh, scale, scratch);
    measure_components(bw, n, scale, intrinsics, scratch);
    let (chosen, best) = choose(prop, prior, exclude, near, scale, scratch);
    let keep = mask_of_chosen(codes, depth, (w, h, win), bw, bh, &chosen, scratch);
    let mut seg = Segmented {
        pixels: keep,
        components: n,
        chosen: chosen.len(),
        dropped: accepted - keep,
        centroid: None,
        best: best.map(|b| scratch.comps[b].centroid),
        area_m2: 0.0,
    };
    let (mut acc, mut total) = (Vec3::zeros(), 0f64);
    for &c in &chosen {
        let comp = &scratch.comps[c as usize];
        acc += comp.centroid * comp.pixels as f32;
        total += comp.pixels as f64;
        seg.area_m2 += comp.area_m2 as f32;
    }
    if total > 0.0 {
        seg.centroid = Some(acc / total as f32);
    }
    seg
}

/// Clears from `codes` (this prop's class codes of a `width x height` frame, 0: not the prop)
/// the depth components that other props' palettes explain better (module doc, step 3),
/// looking only within `win` (the tracker's window; codes outside it are left as they are):
/// `rival` (same size) is nonzero where another prop's palette accepts the pixel. Components
/// are those of step 2 over the pixels that either accepts; a component is the other prop's
/// when the pixels only the others accept outnumber this palette's by [`RIVAL_RATIO`].
/// Returns the pixels cleared; with no depth, or buffers of the wrong size, nothing is
/// cleared.
#[allow(clippy::too_many_arguments)]
pub fn drop_rivals(
    codes: &mut [u8],
    rival: &[u8],
    depth: &[u16],
    scale: f32,
    intrinsics: &Intrinsics,
    win: Window,
    scratch: &mut SegmentScratch,
) -> usize {
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    let n = w * h;
    if depth.len() != n || codes.len() != n || rival.len() != n || scale.is_nan() || scale <= 0.0 {
        return 0;
    }
    let mut claims = std::mem::take(&mut scratch.claims);
    claims.clear();
    claims.resize(n, 0);
    for r in window_rows(win, w, h) {
        for ((c, &k), &v) in claims[r.clone()]
            .iter_mut()
            .zip(&codes[r.clone()])
            .zip(&rival[r])
        {
            *c = u8::from(k != 0) | (u8::from(v != 0) << 1);
        }
    }
    let (bw, bh) = (w.div_ceil(BLOCK), h.div_ceil(BLOCK));
    block_stats(&claims, depth, (w, h, win), bw, bh, scratch);
    let comps = label_components(bw, bh, scale, scratch);
    scratch.tally.clear();
    scratch.tally.resize(comps, [0; 2]);
    let (label, tally) = (&scratch.label, &mut scratch.tally);
    for (i, l) in labelled_pixels(win, (w, h), bw, label) {
        let c = claims[i];
        let t = &mut tally[l as usize];
        // Pixels both palettes accept are no evidence either way.
        t[0] += u64::from(c & 1);
        t[1] += u64::from(c == 2);
    }
    let rivals = |t: &[u64; 2]| t[1] as f32 > RIVAL_RATIO * t[0] as f32;
    let mut cleared = 0;
    if tally.iter().any(rivals) {
        for (i, l) in labelled_pixels(win, (w, h), bw, label) {
            if codes[i] != 0 && rivals(&tally[l as usize]) {
                codes[i] = 0;
                cleared += 1;
            }
        }
    }
    scratch.claims = claims;
    cleared
}

/// Width of a bin of [`peel_front`]'s depth histogram, metres.
pub const PEEL_BIN_M: f32 = 0.005;

/// A bin of [`peel_front`]'s histogram with at most this fraction of the mask's pixels is a
/// valley between two layers (the flying pixels between a finger and the prop behind it fill
/// one with about 0.05%; the prop's own surface fills every bin it spans with over 0.5%).
pub const PEEL_VALLEY: f32 = 0.002;

/// Bins of [`peel_front`]'s histogram: 5 m at 5 mm; depths beyond fall into the last.
const PEEL_BINS: usize = 1024;

/// Clears from a mask (`codes` of a `w x h` frame, 0: not the prop; only `win` is looked at)
/// the depth layers in front of its largest one: the depths of its pixels (`depth`, `scale`
/// metres per unit) binned by [`PEEL_BIN_M`] from the nearest, the bins split into layers at
/// valleys (bins with at most [`PEEL_VALLEY`] of the pixels), and every pixel nearer than
/// the layer with the most pixels cleared. Fingers of the prop's colours over it lie in thin
/// layers 2-10 cm in front of it and join its depth component; without a filter state only
/// this tells them from it (Spot in room 3005: two fingers at 0.41-0.45 m, 20,000 px, over
/// Spot's 20,000 px at 0.47-0.60 m, pulled every fit 30-70 deg off). A part of the prop
/// nearer than a gap in its own depths goes too; the fit and the acquisition test judge what
/// is left. Pixels without depth are kept. Returns the pixels cleared: 0 when the largest
/// layer is the nearest, or with no depth or buffers of the wrong size.
pub fn peel_front(
    codes: &mut [u8],
    depth: &[u16],
    scale: f32,
    (w, h, win): (usize, usize, Window),
    scratch: &mut SegmentScratch,
) -> usize {
    if depth.len() != w * h || codes.len() != w * h || scale.is_nan() || scale <= 0.0 {
        return 0;
    }
    let bin = (PEEL_BIN_M / scale).clamp(1.0, f32::from(u16::MAX)) as u32;
    let in_mask = |k: u8, d: u16| k != 0 && d != 0;
    let nearest = window_rows(win, w, h)
        .flat_map(|r| codes[r.clone()].iter().zip(&depth[r]))
        .filter(|(&k, &d)| in_mask(k, d))
        .map(|(_, &d)| d)
        .min();
    let Some(nearest) = nearest else {
        return 0;
    };
    let index = |d: u16| (u32::from(d - nearest) / bin).min(PEEL_BINS as u32 - 1) as usize;
    let hist = &mut scratch.hist;
    hist.clear();
    hist.resize(PEEL_BINS, 0);
    let mut total = 0u64;
    for r in window_rows(win, w, h) {
        for (&k, &d) in codes[r.clone()].iter().zip(&depth[r]) {
            if in_mask(k, d) {
                hist[index(d)] += 1;
                total += 1;
            }
        }
    }
    let Some(start) = largest_layer(hist, (total as f32 * PEEL_VALLEY) as u64) else {
        return 0;
    };
    if start == 0 {
        return 0;
    }
    let mut cleared = 0;
    for r in window_rows(win, w, h) {
        for (k, &d) in codes[r.clone()].iter_mut().zip(&depth[r]) {
            if in_mask(*k, d) && index(d) < start {
                *k = 0;
                cleared += 1;
            }
        }
    }
    cleared
}

/// The first bin of the layer of `hist` with the most pixels, layers being the runs of bins
/// with over `valley` pixels; `None` when no bin has.
fn largest_layer(hist: &[u64], valley: u64) -> Option<usize> {
    let (mut best, mut best_sum) = (None, 0u64);
    let (mut start, mut sum) = (0usize, 0u64);
    for (i, &c) in hist.iter().chain(std::iter::once(&0)).enumerate() {
        if c > valley {
            if sum == 0 {
                start = i;
            }
            sum += c;
        } else if sum > 0 {
            if sum > best_sum {
                (best, best_sum) = (Some(start), sum);
            }
            sum = 0;
        }
    }
    best
}

/// The pixels of `win` (in a row-major `w x h` image) that lie in a labelled block (`label`
/// per block, `bw` blocks a row; `u32::MAX`: none): `(pixel index, component)`.
fn labelled_pixels(
    win: Window,
    (w, h): (usize, usize),
    bw: usize,
    label: &[u32],
) -> impl Iterator<Item = (usize, u32)> + '_ {
    window_rows(win, w, h).flat_map(move |r| {
        let brow = &label[r.start / w / BLOCK * bw..][..bw];
        let x0 = r.start % w;
        r.enumerate()
            .map(move |(j, i)| (i, brow[(x0 + j) / BLOCK]))
            .filter(|&(_, l)| l != u32::MAX)
    })
}

/// Zeroes the codes of a row-major `w x h` image outside `win`.
fn clear_outside(codes: &mut [u8], w: usize, h: usize, win: Window) {
    let x0 = (win[0] as usize).min(w);
    let x1 = x0.saturating_add(win[2] as usize).min(w);
    let y0 = (win[1] as usize).min(h);
    let y1 = y0.saturating_add(win[3] as usize).min(h);
    for (y, row) in codes.chunks_exact_mut(w).enumerate() {
        if y < y0 || y >= y1 || x0 >= x1 {
            row.fill(0);
        } else {
            row[..x0].fill(0);
            row[x1..].fill(0);
        }
    }
}

/// Per block: accepted pixels and the nearest accepted depth (0: none), over the pixels of
/// `win` (the codes are 0 outside it).
fn block_stats(
    codes: &[u8],
    depth: &[u16],
    (w, h, win): (usize, usize, Window),
    bw: usize,
    bh: usize,
    s: &mut SegmentScratch,
) {
    s.count.clear();
    s.count.resize(bw * bh, 0);
    // Branch-free (in a cluttered room half the pixels are accepted, at random to a branch
    // predictor): the nearest depth less one, u16::MAX for none, then back.
    s.zmin.clear();
    s.zmin.resize(bw * bh, u16::MAX);
    for r in window_rows(win, w, h) {
        let (y, x0) = (r.start / w, r.start % w);
        let row = y / BLOCK * bw;
        // A block's pixels of this row at a time: one update of its sums, not one a pixel.
        for (b, (cs, ds)) in block_runs(x0, &codes[r.clone()], &depth[r]) {
            let (mut n, mut z) = (0u32, u16::MAX);
            for (&k, &d) in cs.iter().zip(ds) {
                let on = k != 0;
                n += u32::from(on);
                z = z.min(if on && d != 0 { d - 1 } else { u16::MAX });
            }
            s.count[row + b] += n;
            s.zmin[row + b] = s.zmin[row + b].min(z);
        }
    }
    for z in &mut s.zmin {
        *z = if *z == u16::MAX { 0 } else { *z + 1 };
    }
}

/// The pixels of a row segment starting at column `x0` (`codes` and `depth` of equal length),
/// block by block: `(block column, its codes, its depths)`.
fn block_runs<'a>(
    x0: usize,
    codes: &'a [u8],
    depth: &'a [u16],
) -> impl Iterator<Item = (usize, (&'a [u8], &'a [u16]))> {
    let head = ((BLOCK - x0 % BLOCK) % BLOCK).min(codes.len());
    let (ch, ct) = codes.split_at(head);
    let (dh, dt) = depth.split_at(head.min(depth.len()));
    let first = (!ch.is_empty()).then_some((x0 / BLOCK, (ch, dh)));
    let start = x0.div_ceil(BLOCK);
    first.into_iter().chain(
        ct.chunks(BLOCK)
            .zip(dt.chunks(BLOCK))
            .enumerate()
            .map(move |(i, cd)| (start + i, cd)),
    )
}

/// The mutable codes of a row segment starting at column `x0`, block by block, with their
/// depths: `(block column, its codes, its depths)`.
fn block_runs_mut<'a>(
    x0: usize,
    codes: &'a mut [u8],
    depth: &'a [u16],
) -> impl Iterator<Item = (usize, (&'a mut [u8], &'a [u16]))> {
    let head = ((BLOCK - x0 % BLOCK) % BLOCK).min(codes.len());
    let (ch, ct) = codes.split_at_mut(head);
    let (dh, dt) = depth.split_at(head.min(depth.len()));
    let first = (!ch.is_empty()).then_some((x0 / BLOCK, (ch, dh)));
    let start = x0.div_ceil(BLOCK);
    first.into_iter().chain(
        ct.chunks_mut(BLOCK)
            .zip(dt.chunks(BLOCK))
            .enumerate()
            .map(move |(i, cd)| (start + i, cd)),
    )
}

/// Union-find over the on blocks with depth; `label` gets a component index per block
/// (`u32::MAX`: none). Returns the number of components.
fn label_components(bw: usize, bh: usize, scale: f32, s: &mut SegmentScratch) -> usize {
    let nb = bw * bh;
    s.parent.clear();
    s.parent.extend(0..nb as u32);
    let on = |s: &SegmentScratch, b: usize| s.count[b] >= MIN_BLOCK_PIXELS && s.zmin[b] != 0;
    let joins = |a: u16, b: u16| {
        let (za, zb) = (f32::from(a) * scale, f32::from(b) * scale);
        (za - zb).abs() <= JOIN_M + JOIN_PER_M * za.min(zb)
    };
    for by in 0..bh {
        for bx in 0..bw {
            let b = by * bw + bx;
            if !on(s, b) {
                continue;
            }
            // Left, up-left, up, up-right: each pair once.
            let mut nbrs = [usize::MAX; 4];
            if bx > 0 {
                nbrs[0] = b - 1;
            }
            if by > 0 {
                nbrs[2] = b - bw;
                if bx > 0 {
                    nbrs[1] = b - bw - 1;
                }
                if bx + 1 < bw {
                    nbrs[3] = b - bw + 1;
                }
            }
            for nb_ in nbrs {
                if nb_ != usize::MAX && on(s, nb_) && joins(s.zmin[b], s.zmin[nb_]) {
                    let (ra, rb) = (
                        find(&mut s.parent, b as u32),
                        find(&mut s.parent, nb_ as u32),
                    );
                    if ra != rb {
                        s.parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
            }
        }
    }
    s.label.clear();
    s.label.resize(nb, u32::MAX);
    s.roots.clear();
    s.roots.resize(nb, u32::MAX);
    let mut n = 0u32;
    for b in 0..nb {
        if !on(s, b) {
            continue;
        }
        let r = find(&mut s.parent, b as u32) as usize;
        if s.roots[r] == u32::MAX {
            s.roots[r] = n;
            n += 1;
        }
        s.label[b] = s.roots[r];
    }
    n as usize
}

/// Pixel counts, depth range, metric area and 3-D centroid per component.
fn measure_components(bw: usize, n: usize, scale: f32, k: &Intrinsics, s: &mut SegmentScratch) {
    s.comps.clear();
    s.comps.resize(
        n,
        Component {
            zmin: u16::MAX,
            ..Default::default()
        },
    );
    for (b, &l) in s.label.iter().enumerate() {
        if l == u32::MAX {
            continue;
        }
        let c = &mut s.comps[l as usize];
        let cnt = u64::from(s.count[b]);
        let z = f64::from(s.zmin[b]) * f64::from(scale);
        let (bx, by) = ((b % bw) * BLOCK, (b / bw) * BLOCK);
        c.pixels += cnt;
        c.sx += cnt as f64 * (bx as f64 + 1.5);
        c.sy += cnt as f64 * (by as f64 + 1.5);
        c.sz += cnt as f64 * z;
        c.zmin = c.zmin.min(s.zmin[b]);
        c.zmax = c.zmax.max(s.zmin[b]);
        c.area_m2 += cnt as f64 * z * z / (f64::from(k.fx) * f64::from(k.fy));
    }
    for c in &mut s.comps {
        if c.pixels == 0 {
            continue;
        }
        let p = c.pixels as f64;
        let px = crate::math::Vec2::new((c.sx / p) as f32, (c.sy / p) as f32);
        c.centroid = k.unproject(&px, (c.sz / p) as f32);
    }
}

/// A component whose centroid lies this close to [`segment_excluding`]'s `near` centre is
/// the refused candidate itself, metres (the same pixels give the same centroid).
const SAME_CENTROID_M: f32 = 1e-3;

/// The components that are the prop (module doc, step 3), and without a prior the index of
/// the largest one.
fn choose(
    prop: &PropExtent,
    prior: Option<&Prior>,
    exclude: &[Prior],
    near: Option<&Prior>,
    scale: f32,
    s: &SegmentScratch,
) -> (Vec<u32>, Option<usize>) {
    let comps = &s.comps;
    if let Some(p) = prior {
        // Another tracked prop near this one: what lies nearer its centre is its.
        let theirs = |c: &Component| {
            let mine = (c.centroid - p.position).norm();
            exclude.iter().any(|e| {
                let d = (c.centroid - e.position).norm();
                d <= e.gate_m && d < mine
            })
        };
        let kept = (0..comps.len() as u32)
            .filter(|&i| {
                let c = &comps[i as usize];
                (c.centroid - p.position).norm() <= p.gate_m && !theirs(c)
            })
            .collect();
        return (kept, None);
    }
    let refused =
        |c: &Component| near.is_some_and(|n| (c.centroid - n.position).norm() <= SAME_CENTROID_M);
    let beside = |c: &Component| {
        near.is_none_or(|n| (c.centroid - n.position).norm() <= n.gate_m) && !refused(c)
    };
    let elsewhere = |c: &Component| {
        exclude
            .iter()
            .all(|e| (c.centroid - e.position).norm() > e.gate_m)
    };
    let plausible = |c: &Component| {
        let a = c.area_m2 as f32;
        a >= prop.mean_area_m2 / 8.0
            && a <= 3.0 * prop.mean_area_m2
            && c.centroid.z <= prop.max_range_m
            && elsewhere(c)
            && beside(c)
    };
    // A candidate is a plausible component with the smaller ones whose centroids lie within
    // the prop's diameter of it: pieces of the prop that a finger or its IR shadow split off
    // (a part's centroid is within the radius of the prop's centroid). A piece wholly in
    // front of it is not one: fingers over the prop, in the prop's hue after the JPEG's chroma
    // subsampling, lie over its surface (room 8 after the prop's return: 1,390 px of them
    // 5 cm before a 3,900 px sponge pulled its first fits off).
    // Depth units (the scale is positive and finite: `segment_excluding` checks it).
    let front = (FRONT_MARGIN_M / scale).min(f32::from(u16::MAX)) as u16;
    let in_front = |i: usize, best: usize| comps[i].zmax.saturating_add(front) < comps[best].zmin;
    let piece = |best: usize, i: usize| {
        i == best
            || ((comps[i].centroid - comps[best].centroid).norm() <= 2.0 * prop.radius_m
                && comps[i].area_m2 as f32 <= prop.mean_area_m2
                && !in_front(i, best)
                && elsewhere(&comps[i])
                && !refused(&comps[i]))
    };
    let Some(best) = (0..comps.len())
        .filter(|&i| plausible(&comps[i]))
        .max_by_key(|&i| comps[i].pixels)
    else {
        return (Vec::new(), None);
    };
    let kept = (0..comps.len())
        .filter(|&i| piece(best, i))
        .map(|i| i as u32)
        .collect();
    (kept, Some(best))
}

/// Clears the codes outside the chosen components (module doc, step 4); returns the pixels
/// kept.
fn mask_of_chosen(
    codes: &mut [u8],
    depth: &[u16],
    (w, h, win): (usize, usize, Window),
    bw: usize,
    bh: usize,
    chosen: &[u32],
    s: &mut SegmentScratch,
) -> usize {
    let nb = bw * bh;
    // Per block: 1 chosen with depth, 2 depthless next to a chosen block, 0 dropped.
    s.keep.clear();
    s.keep.resize(nb, 0);
    let (mut zlo, mut zhi) = (u16::MAX, 0u16);
    for b in 0..nb {
        let l = s.label[b];
        if l != u32::MAX && chosen.contains(&l) {
            s.keep[b] = 1;
            let c = &s.comps[l as usize];
            zlo = zlo.min(c.zmin);
            zhi = zhi.max(c.zmax);
        }
    }
    if chosen.is_empty() {
        codes.iter_mut().for_each(|k| *k = 0);
        return 0;
    }
    for by in 0..bh {
        for bx in 0..bw {
            let b = by * bw + bx;
            if s.keep[b] != 0 || s.count[b] == 0 || s.zmin[b] != 0 {
                continue;
            }
            let touches = (by.saturating_sub(1)..=(by + 1).min(bh - 1)).any(|yy| {
                (bx.saturating_sub(1)..=(bx + 1).min(bw - 1)).any(|xx| s.keep[yy * bw + xx] == 1)
            });
            if touches {
                s.keep[b] = 2;
            }
        }
    }
    // Depth units: 2 cm before and 4 cm behind the chosen range, at 1 mm per unit or finer.
    let lo = zlo.saturating_sub(20);
    let hi = zhi.saturating_add(40);
    let mut kept = 0;
    for r in window_rows(win, w, h) {
        let (y, x0) = (r.start / w, r.start % w);
        let row = y / BLOCK * bw;
        for (b, (cs, ds)) in block_runs_mut(x0, &mut codes[r.clone()], &depth[r]) {
            let mode = s.keep[row + b];
            // Branch-free, as in `block_stats`.
            for (k, &d) in cs.iter_mut().zip(ds) {
                let keep = *k != 0
                    && match mode {
                        1 => d == 0 || (lo..=hi).contains(&d),
                        2 => true,
                        _ => false,
                    };
                kept += usize::from(keep);
                *k = if keep { *k } else { 0 };
            }
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Intrinsics {
        Intrinsics::d435_colour()
    }

    /// Paints the rectangle `xs` x `ys` of a `w`-wide frame with class `code` at depth `z`.
    fn patch(
        (codes, depth): (&mut [u8], &mut [u16]),
        w: usize,
        xs: std::ops::Range<usize>,
        ys: std::ops::Range<usize>,
        (code, z): (u8, u16),
    ) {
        for y in ys {
            codes[y * w + xs.start..y * w + xs.end].fill(code);
            depth[y * w + xs.start..y * w + xs.end].fill(z);
        }
    }

    /// A frame with a prop-coloured patch at 0.5 m (the prop, 80x60 px) and a big one on the
    /// wall at 2.5 m (200x200 px), depth everywhere.
    fn scene() -> (Vec<u8>, Vec<u16>) {
        let k = camera();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut codes = vec![0u8; w * h];
        let mut depth = vec![2500u16; w * h];
        patch((&mut codes, &mut depth), w, 500..700, 50..250, (1, 2500));
        patch((&mut codes, &mut depth), w, 200..280, 200..260, (2, 500));
        (codes, depth)
    }

    fn extent() -> PropExtent {
        // 80x60 px at 0.5 m is about 6.4 x 4.8 cm: 31 cm^2.
        PropExtent {
            radius_m: 0.05,
            mean_area_m2: 0.003,
            max_range_m: 1.5,
        }
    }

    /// [`segment`] of a frame of [`camera`] (depth in millimetres) without a prior, for the
    /// prop of [`extent`].
    fn acquire(codes: &mut [u8], depth: &[u16]) -> Segmented {
        let mut s = SegmentScratch::default();
        segment(codes, depth, 0.001, &camera(), &extent(), None, &mut s)
    }

    #[test]
    fn the_prop_sized_near_component_is_kept_and_the_wall_dropped() {
        let (mut codes, depth) = scene();
        let seg = acquire(&mut codes, &depth);
        assert_eq!(seg.components, 2);
        assert_eq!(seg.chosen, 1);
        assert_eq!(seg.pixels, 80 * 60);
        assert_eq!(seg.dropped, 200 * 200);
        let c = seg.centroid.unwrap();
        assert!((c.z - 0.5).abs() < 0.01, "{c:?}");
        assert!(codes.iter().all(|&k| k != 1));
    }

    #[test]
    fn a_component_that_another_palette_explains_better_is_dropped() {
        // Two patches at 0.5 and 0.6 m. The left one is another prop: its palette accepts all
        // of it, this one's only every third column (its brown patches), so twice as many are
        // the other's alone. The right one is this prop, which the other palette accepts half
        // of (none of it the other's alone).
        let k = camera();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut codes = vec![0u8; w * h];
        let mut rival = vec![0u8; w * h];
        let mut depth = vec![2500u16; w * h];
        for y in 200..260 {
            for x in 100..200 {
                rival[y * w + x] = 1;
                codes[y * w + x] = u8::from(x % 3 == 0);
                depth[y * w + x] = 500;
            }
            for x in 400..480 {
                codes[y * w + x] = 2;
                rival[y * w + x] = u8::from(x % 2 == 0);
                depth[y * w + x] = 600;
            }
        }
        let before = codes.clone();
        let mut s = SegmentScratch::default();
        let whole = full_window(k.width, k.height);
        let cleared = drop_rivals(&mut codes, &rival, &depth, 0.001, &k, whole, &mut s);
        let ours_left = before[..].iter().filter(|&&c| c == 1).count();
        assert_eq!(cleared, ours_left, "only the other prop's patch is cleared");
        assert!(codes.iter().all(|&c| c != 1));
        assert_eq!(codes.iter().filter(|&&c| c == 2).count(), 60 * 80);
        // Without depth nothing is told apart, so nothing is cleared.
        let mut again = before.clone();
        assert_eq!(
            drop_rivals(&mut again, &rival, &[], 0.001, &k, whole, &mut s),
            0
        );
        assert_eq!(again, before);
        // Outside the window nothing is looked at.
        let left = [0, 0, 300, k.height];
        let right = [300, 0, k.width - 300, k.height];
        assert_eq!(
            drop_rivals(&mut again, &rival, &depth, 0.001, &k, right, &mut s),
            0
        );
        assert_eq!(again, before);
        assert_eq!(
            drop_rivals(&mut again, &rival, &depth, 0.001, &k, left, &mut s),
            ours_left
        );
    }

    #[test]
    fn a_piece_that_a_finger_split_off_stays_with_the_prop() {
        // The prop at 0.5 m, a finger's IR shadow (no depth) across it, the far piece of a
        // steeply turned prop at 0.56 m: its centroid is 7 cm from the near piece's, beyond
        // the prop's 5 cm radius but within its diameter.
        let (w, h) = (848usize, 480usize);
        let mut codes = vec![0u8; w * h];
        let mut depth = vec![2500u16; w * h];
        for y in 200..260 {
            for x in 200..312 {
                codes[y * w + x] = 2;
                depth[y * w + x] = match x {
                    ..260 => 500,
                    260..272 => 0,
                    _ => 560,
                };
            }
        }
        let seg = acquire(&mut codes, &depth);
        assert_eq!(seg.chosen, 2, "{seg:?}");
        assert_ne!(codes[230 * w + 290], 0, "the far piece was dropped");
        assert_ne!(codes[230 * w + 230], 0);
    }

    /// A 200 x 100 px prop whose depth runs from 480 to 529 mm down it (a turned surface),
    /// and over it, with their own depth, two finger strips at `fingers` mm (x 100-140 and
    /// 160-200, y 60-200: partly beyond it); the frame is [`camera`]'s, depth in millimetres.
    fn held(fingers: [u16; 2]) -> (Vec<u8>, Vec<u16>) {
        let (w, h) = (848usize, 480usize);
        let mut codes = vec![0u8; w * h];
        let mut depth = vec![0u16; w * h];
        for y in 100..200 {
            for x in 100..300 {
                codes[y * w + x] = 1;
                depth[y * w + x] = 480 + (y - 100) as u16 / 2;
            }
        }
        for (xs, z) in [(100..140, fingers[0]), (160..200, fingers[1])] {
            patch((&mut codes, &mut depth), w, xs, 60..200, (2, z));
        }
        (codes, depth)
    }

    fn peel(codes: &mut [u8], depth: &[u16]) -> usize {
        let mut s = SegmentScratch::default();
        peel_front(
            codes,
            depth,
            0.001,
            (848, 480, full_window(848, 480)),
            &mut s,
        )
    }

    #[test]
    fn fingers_in_front_of_the_prop_are_peeled_off_down_to_it() {
        // Two fingers at 420 and 445 mm, in front of a prop from 480 mm: both peeled, the prop
        // kept whole.
        let (codes, depth) = held([420, 445]);
        let mut peeled = codes.clone();
        let fingers = codes.iter().filter(|&&k| k == 2).count();
        assert_eq!(peel(&mut peeled, &depth), fingers);
        assert!(peeled.iter().all(|&k| k != 2));
        assert_eq!(
            peeled.iter().filter(|&&k| k == 1).count(),
            codes.iter().filter(|&&k| k == 1).count()
        );
        // Pixels without depth stay.
        let mut holed = depth.clone();
        holed[150 * 848 + 120] = 0;
        let mut peeled = codes.clone();
        peel(&mut peeled, &holed);
        assert_eq!(peeled[150 * 848 + 120], 2);
    }

    #[test]
    fn a_mask_whose_nearest_layer_is_its_largest_is_not_peeled() {
        // The prop alone: one layer.
        let (mut codes, mut depth) = held([0, 0]);
        for (k, d) in codes.iter_mut().zip(&mut depth) {
            if *k == 2 {
                (*k, *d) = (0, 0);
            }
        }
        let kept = codes.clone();
        assert_eq!(peel(&mut codes, &depth), 0);
        assert_eq!(codes, kept);
        // Fingers within the prop's depth are part of its layer: nothing to peel.
        let (mut codes, depth) = held([500, 520]);
        assert_eq!(peel(&mut codes, &depth), 0);
        // A palm larger than the prop in front of it: the nearest layer is the largest, and
        // nothing says which is the prop.
        let (w, mut codes, mut depth) = (848usize, vec![0u8; 848 * 480], vec![0u16; 848 * 480]);
        patch((&mut codes, &mut depth), w, 100..400, 50..250, (2, 400));
        patch((&mut codes, &mut depth), w, 400..450, 50..100, (1, 500));
        assert_eq!(peel(&mut codes, &depth), 0);
    }

    #[test]
    fn fingers_in_front_of_the_prop_are_not_a_piece_of_it() {
        // The prop at 0.5 m and, 5 cm before it (beyond the join distance: a component of
        // their own, within the prop's diameter), three fingers of its hue.
        let (w, h) = (848usize, 480usize);
        let mut codes = vec![0u8; w * h];
        let mut depth = vec![2500u16; w * h];
        for y in 200..260 {
            for x in 200..300 {
                codes[y * w + x] = 2;
                depth[y * w + x] = 500;
            }
        }
        for y in 180..280 {
            for x in (240..300).filter(|x| x % 20 < 12) {
                depth[y * w + x] = 450;
                codes[y * w + x] = 2;
            }
        }
        let mut behind = depth.clone();
        let mut kept = codes.clone();
        let seg = acquire(&mut kept, &depth);
        let on = |m: &[u8], d: u16| (0..w * h).filter(|&i| m[i] != 0 && depth[i] == d).count();
        assert_eq!(
            on(&kept, 450),
            0,
            "finger pixels stayed in the mask: {seg:?}"
        );
        // The strips of the prop between the fingers stay with it.
        assert_eq!(on(&kept, 500), on(&codes, 500), "{seg:?}");
        // The same pieces 5 cm behind the prop's surface are the prop's (a turned prop).
        for v in behind.iter_mut().filter(|v| **v == 450) {
            *v = 550;
        }
        let mut kept = codes.clone();
        acquire(&mut kept, &behind);
        assert_eq!(kept, codes, "a piece behind was dropped");
    }

    #[test]
    fn block_runs_split_a_row_at_the_block_boundaries() {
        let codes: Vec<u8> = (0..11).collect();
        let depth: Vec<u16> = (100..111).collect();
        let runs: Vec<_> = block_runs(2, &codes, &depth)
            .map(|(b, (c, d))| (b, c.to_vec(), d.len()))
            .collect();
        assert_eq!(
            runs,
            vec![
                (0, vec![0, 1], 2),
                (1, vec![2, 3, 4, 5], 4),
                (2, vec![6, 7, 8, 9], 4),
                (3, vec![10], 1)
            ]
        );
        let aligned: Vec<_> = block_runs(4, &codes[..5], &depth[..5])
            .map(|(b, (c, _))| (b, c.len()))
            .collect();
        assert_eq!(aligned, vec![(1, 4), (2, 1)]);
        let mut m = codes.clone();
        let cols: Vec<_> = block_runs_mut(7, &mut m, &depth)
            .map(|(b, (c, _))| (b, c.len()))
            .collect();
        assert_eq!(cols, vec![(1, 1), (2, 4), (3, 4), (4, 2)]);
        assert_eq!(block_runs(3, &[], &[]).count(), 0);
    }

    #[test]
    fn a_prior_keeps_what_is_near_it_and_nothing_else() {
        let (codes0, depth) = scene();
        let k = camera();
        let mut s = SegmentScratch::default();
        // Near the wall patch: the wall patch is kept, however large, but only where the gate's
        // ball can reach in the image.
        let wall = k.unproject(&crate::math::Vec2::new(600.0, 150.0), 2.5);
        let prior = Prior {
            position: wall,
            gate_m: 0.2,
        };
        let win = prior.window(&k);
        assert!(
            win[2] > 50 && win[2] < 200 && win[3] > 50 && win[3] < 200,
            "{win:?}"
        );
        let w = k.width as usize;
        let inside = |i: usize| {
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            x >= win[0] && x < win[0] + win[2] && y >= win[1] && y < win[1] + win[3]
        };
        let expected = (0..codes0.len())
            .filter(|&i| codes0[i] != 0 && inside(i) && depth[i] > 2000)
            .count();
        let mut codes = codes0.clone();
        let seg = segment(
            &mut codes,
            &depth,
            0.001,
            &k,
            &extent(),
            Some(&prior),
            &mut s,
        );
        assert_eq!(seg.pixels, expected);
        assert!(expected > 50 * 50);
        assert!((0..codes.len()).all(|i| codes[i] == 0 || inside(i)));
        // Far from both: nothing.
        let mut codes = codes0.clone();
        let seg = segment(
            &mut codes,
            &depth,
            0.001,
            &k,
            &extent(),
            Some(&Prior {
                position: Vec3::new(0.0, 0.0, 1.2),
                gate_m: 0.1,
            }),
            &mut s,
        );
        assert_eq!(seg.pixels, 0);
        assert!(codes.iter().all(|&c| c == 0));
    }

    #[test]
    fn another_tracked_prop_within_the_gate_stays_the_others() {
        // This prop at 0.5 m, a second one 8 cm to its right, both within this prior's gate:
        // with the other tracked there, only this one is kept.
        let k = camera();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut codes0 = vec![0u8; w * h];
        let mut depth = vec![2500u16; w * h];
        patch((&mut codes0, &mut depth), w, 300..340, 200..240, (1, 500));
        patch((&mut codes0, &mut depth), w, 400..440, 200..240, (1, 500));
        let at = |x: f32| k.unproject(&crate::math::Vec2::new(x, 220.0), 0.5);
        let prior = Prior {
            position: at(320.0),
            gate_m: 0.15,
        };
        let other = Prior {
            position: at(420.0),
            gate_m: 0.06,
        };
        let mut s = SegmentScratch::default();
        let run = |exclude: &[Prior], s: &mut SegmentScratch| {
            let mut codes = codes0.clone();
            let seg = segment_excluding(
                &mut codes,
                &depth,
                0.001,
                &k,
                &extent(),
                Some(&prior),
                exclude,
                None,
                s,
            );
            (seg, codes)
        };
        let (seg, _) = run(&[], &mut s);
        assert_eq!((seg.chosen, seg.pixels), (2, 2 * 40 * 40));
        let (seg, codes) = run(&[other], &mut s);
        assert_eq!((seg.chosen, seg.pixels), (1, 40 * 40));
        assert_ne!(codes[220 * w + 320], 0);
        assert_eq!(codes[220 * w + 420], 0);
    }

    #[test]
    fn beside_a_refused_hand_the_prop_behind_it_is_chosen() {
        // A palm of the prop's colours at 0.37 m (100x80 px), the prop 8 cm behind it and
        // partly hidden by it (50x60 px seen): the palm is the largest candidate, with the prop
        // as its piece. Near the palm, the palm left out, the prop alone.
        let k = camera();
        let (w, h) = (k.width as usize, k.height as usize);
        let mut codes0 = vec![0u8; w * h];
        let mut depth = vec![2500u16; w * h];
        patch((&mut codes0, &mut depth), w, 200..300, 200..280, (1, 370));
        patch((&mut codes0, &mut depth), w, 300..350, 210..270, (2, 450));
        let mut s = SegmentScratch::default();
        let mut codes = codes0.clone();
        let first = acquire(&mut codes, &depth);
        assert_eq!((first.chosen, first.pixels), (2, 100 * 80 + 50 * 60));
        let palm = first.best.unwrap();
        assert!((palm.z - 0.37).abs() < 0.01, "{palm:?}");
        let near = Prior {
            position: palm,
            gate_m: 2.0 * extent().radius_m,
        };
        let mut codes = codes0.clone();
        let beside = segment_excluding(
            &mut codes,
            &depth,
            0.001,
            &k,
            &extent(),
            None,
            &[],
            Some(&near),
            &mut s,
        );
        assert_eq!((beside.chosen, beside.pixels), (1, 50 * 60), "{beside:?}");
        assert!(codes.iter().all(|&c| c != 1));
        assert!((beside.best.unwrap().z - 0.45).abs() < 0.01);
        // Nothing beside a prop alone: its own component is left out.
        let alone = Prior {
            position: beside.best.unwrap(),
            gate_m: 0.1,
        };
        let mut only: Vec<u8> = codes0.iter().map(|&c| u8::from(c == 2) * 2).collect();
        let none = segment_excluding(
            &mut only,
            &depth,
            0.001,
            &k,
            &extent(),
            None,
            &[],
            Some(&alone),
            &mut s,
        );
        assert_eq!(none.pixels, 0, "{none:?}");
    }

    #[test]
    fn holes_on_the_prop_stay_and_a_finger_does_not_split_it_away() {
        let (mut codes, mut depth) = scene();
        let w = camera().width as usize;
        // A dark patch without depth on the prop, and a finger (not accepted) across it.
        for y in 220..226 {
            for x in 230..236 {
                depth[y * w + x] = 0;
            }
        }
        for y in 200..260 {
            for x in 250..256 {
                codes[y * w + x] = 0;
                depth[y * w + x] = 480;
            }
        }
        let seg = acquire(&mut codes, &depth);
        assert_eq!(seg.pixels, 80 * 60 - 60 * 6, "{seg:?}");
        assert_eq!(codes[223 * w + 233], 2);
    }

    #[test]
    fn without_depth_the_colour_mask_stays() {
        let (mut codes, _) = scene();
        let before = codes.clone();
        let mut s = SegmentScratch::default();
        let seg = segment(&mut codes, &[], 0.001, &camera(), &extent(), None, &mut s);
        assert_eq!(codes, before);
        assert_eq!(seg.pixels, 80 * 60 + 200 * 200);
    }
}
