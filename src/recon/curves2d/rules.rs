//! Which label boundaries are which feature curve: every crack between two differing pixels of the
//! cleaned parsing map, where one side is a garment of the outfit, is named by the garment, the label
//! on the other side, the nearest limb of the projected skeleton, and the boundary's outward normal.

// The rules, per garment (U: an upper garment or dress, B: pants or skirt):
// - U against face, hair or skin (any arm or head label) near the trunk: the neckline, unless the
//   boundary faces down the body, which is a bare midriff under a short top (the hem). Near an arm:
//   that side's cuff or armhole; a sleeve's cuff must face along the arm towards the hand, so an arm
//   lying across the garment (its outline faces sideways) is not a cuff. A tube has only a neckline.
// - U against B, legs or shoes: the hem, facing down the body. A coat's neck, front and hem are one
//   `opening`, so all of these, and the coat against another upper garment, name it.
// - B against legs or shoes: the pant hems (left or right by the nearest leg, facing along it) or a
//   skirt's hem (facing down). B against skin or an upper-clothes label it does not own: the waist,
//   only when the outfit has no upper garment (otherwise that boundary is the upper garment's hem).
// - Against the background, only where a hem or cuff ends a tube: facing down the body (hems) or
//   along the limb (cuffs, pant hems), within the stricter angle. Such pieces count only when they
//   continue a piece against another label, except a skirt's or dress's hem, which may hang free of
//   the legs; this is what keeps a crotch or a sleeve's underside from reading as a hem.
// - Against the background or skin where no rule above names it: the garment's nearest projected
//   template curve within reach (prior.rs, registered to the pieces the rules named), a background
//   piece again only as a continuation of a piece against another label.
// - Last, a crack is dropped when its garment's registered template curve passes within reach of it
//   only where the posed templates or body hide that curve: it is the outline of what hides it (a
//   shoulder seen from below before the neckline), not the curve. Hanging hems are exempt.
// Boundaries against a bag, scarf or belt, and a bottom against arms (hands in front), are occlusions.

use super::ExtractOptions;
use super::clean::neighbours4;
use super::prior::PriorCurve;
use super::skeleton::{Limb, Nearest, Skeleton, dot};
use crate::capture::{BodyPart, LabelScheme};
use crate::garment::{CurveName, GarmentType, hangs};

/// One boundary crack of a curve: the corners it joins (index y * (w + 1) + x of the corner at
/// pixel coordinates (x - 0.5, y - 0.5)), its midpoint, and whether the far side is background.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Edge {
    pub curve: CurveName,
    /// The garment whose label is on this side of the crack.
    pub garment: GarmentType,
    pub background: bool,
    /// Background pieces of this curve may stand alone (a hanging hem).
    pub free: bool,
    pub corners: [u32; 2],
    pub mid: [f32; 2],
}

/// What a label is to the garment beside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Background,
    /// Face, hair, hat, sunglasses: head and, in ATR and LIP, any bare torso skin.
    Head,
    Arm,
    Leg,
    Shoe,
    UpperCloth,
    LowerCloth,
    Ignore,
}

fn kind_of(part: Option<BodyPart>) -> Kind {
    use BodyPart as P;
    match part {
        Some(P::Background) => Kind::Background,
        Some(P::Face | P::Hair | P::Hat | P::Sunglasses) => Kind::Head,
        Some(P::LeftArm | P::RightArm | P::Glove) => Kind::Arm,
        Some(P::LeftLeg | P::RightLeg | P::Socks) => Kind::Leg,
        Some(P::LeftShoe | P::RightShoe) => Kind::Shoe,
        Some(P::UpperClothes | P::Coat | P::Dress | P::Jumpsuit) => Kind::UpperCloth,
        Some(P::Skirt | P::Pants) => Kind::LowerCloth,
        Some(P::Belt | P::Bag | P::Scarf) | None => Kind::Ignore,
    }
}

/// The curve a garment's upper rim and lower rim make, by type.
fn hem_of(g: GarmentType) -> CurveName {
    match g {
        GarmentType::ShortSleeveUpper | GarmentType::LongSleeveUpper => CurveName::UpperBottom,
        GarmentType::Coat => CurveName::Opening,
        _ => CurveName::BottomCurve,
    }
}

fn has_cuffs(g: GarmentType) -> bool {
    g.curves().contains(&CurveName::LeftCuff)
}

/// Where along an arm a garment's cuff can be: armholes at the root of the upper arm, short sleeves
/// on the upper arm, long sleeves (and a coat's) on the forearm or at the wrist. A boundary against an
/// arm anywhere else is the arm lying in front of or behind the garment.
fn cuff_place(g: GarmentType, near: &Nearest) -> bool {
    match g {
        GarmentType::NoSleeveUpper | GarmentType::Dress => near.bone == 0 && near.along <= ARMHOLE_REACH,
        GarmentType::ShortSleeveUpper => near.bone == 0,
        GarmentType::LongSleeveUpper | GarmentType::Coat => near.bone >= 1,
        _ => false,
    }
}

/// How far a neckline reaches from the neck joint, as a share of the torso (pelvis to neck): its
/// half-width and front drop are well under a third of it.
const NECK_REACH: f32 = 0.4;

/// A silhouette crack named by a sleeve's or trouser leg's template rim faces within this angle
/// (degrees) of the limb's direction: anything but the tube's sides.
const PRIOR_TUBE_END_DEG: f32 = 75.0;

/// The prior registers to the named cracks within this many reaches of it, and moves by at most
/// `PRIOR_SHIFT_LIMIT` reaches.
const PRIOR_REGISTER_REACH: f32 = 3.0;
const PRIOR_SHIFT_LIMIT: f32 = 3.0;

/// Share of the upper arm an armhole reaches from the shoulder joint (the armpit's side included).
const ARMHOLE_REACH: f32 = 0.3;

fn sleeved(g: GarmentType) -> bool {
    matches!(
        g,
        GarmentType::ShortSleeveUpper | GarmentType::LongSleeveUpper | GarmentType::Coat
    )
}

struct Context<'a> {
    labels: &'a [u8],
    w: usize,
    h: usize,
    skeleton: &'a Skeleton,
    options: &'a ExtractOptions,
    cos_other: f32,
    cos_background: f32,
    has_upper: bool,
    prior: Vec<PriorCurve>,
    /// How far from a projected template curve a silhouette crack may be and still be that curve, px.
    prior_reach: f32,
    cos_prior_tube: f32,
}

impl Context<'_> {
    /// Outward unit normal, at a crack's midpoint, of the region of pixels whose labels are in
    /// `inside`: minus the region's first moment over a square window centred on the crack. Centring on
    /// the crack rather than on a pixel keeps the side of a square corner facing sideways.
    fn normal(&self, mid: [f32; 2], inside: &[bool; 256]) -> [f32; 2] {
        let r = self.options.normal_radius.max(1) as f32 + 0.5;
        let (x0, x1) = (
            (mid[0] - r).ceil().max(0.0) as usize,
            (mid[0] + r).floor() as usize,
        );
        let (y0, y1) = (
            (mid[1] - r).ceil().max(0.0) as usize,
            (mid[1] + r).floor() as usize,
        );
        let (mut gx, mut gy) = (0.0f32, 0.0f32);
        for y in y0..=y1.min(self.h - 1) {
            let row = y * self.w;
            for x in x0..=x1.min(self.w - 1) {
                if inside[self.labels[row + x] as usize] {
                    gx += x as f32 - mid[0];
                    gy += y as f32 - mid[1];
                }
            }
        }
        let n = (gx * gx + gy * gy).sqrt();
        if n > 1e-6 { [-gx / n, -gy / n] } else { [0.0, 0.0] }
    }
}

/// The curve a crack names, if any: garment `g` on one side, label kind `other` beyond, `on_head` when
/// that is skin connected to the head. `normal` (outward, of the garment) is evaluated lazily since
/// most cracks are settled by labels alone.
fn classify(
    ctx: &Context<'_>,
    g: GarmentType,
    other: Kind,
    on_head: bool,
    mid: [f32; 2],
    normal: &dyn Fn() -> [f32; 2],
) -> Option<(CurveName, bool)> {
    let sk = ctx.skeleton;
    let tie = ctx.options.side_tie_ratio;
    let faces_down = |cos: f32| dot(normal(), sk.down) >= cos;
    let faces_along = |cos: f32, limb: Limb| dot(normal(), sk.nearest(limb, mid).direction) >= cos;
    let upper = !g.is_bottom();
    match (upper, other) {
        (_, Kind::Ignore) => None,
        (true, Kind::Head | Kind::Arm) => {
            let neck = if g == GarmentType::Coat {
                CurveName::Opening
            } else {
                CurveName::Neck
            };
            if g == GarmentType::Tube {
                return Some((neck, false));
            }
            // Skin joined to the head is the neck's unless it is nearer an arm and at a cuff's place;
            // other skin can only be a cuff's.
            let limbs: &[Limb] = match (on_head, has_cuffs(g)) {
                (true, true) => &[Limb::Trunk, Limb::LeftArm, Limb::RightArm],
                (true, false) => return Some((neck, false)),
                (false, true) => &[Limb::LeftArm, Limb::RightArm],
                (false, false) => return None,
            };
            let (limb, near) = sk.nearest_of(limbs, mid, tie)?;
            let cuff = match limb {
                Limb::LeftArm => CurveName::LeftCuff,
                Limb::RightArm => CurveName::RightCuff,
                // An arm held against the side joins the head's skin too; the neckline stays near the neck.
                _ => return (sk.neck_distance(mid) <= NECK_REACH * sk.torso_px).then_some((neck, false)),
            };
            let at_cuff =
                cuff_place(g, &near) && (!sleeved(g) || dot(normal(), near.direction) >= ctx.cos_other);
            at_cuff.then_some((cuff, false))
        }
        (true, Kind::LowerCloth | Kind::Leg | Kind::Shoe) => {
            faces_down(ctx.cos_other).then_some((hem_of(g), false))
        }
        (true, Kind::UpperCloth) => (g == GarmentType::Coat).then_some((CurveName::Opening, false)),
        (true, Kind::Background) => {
            let limbs: &[Limb] = if sleeved(g) {
                &[
                    Limb::Trunk,
                    Limb::LeftArm,
                    Limb::RightArm,
                    Limb::LeftLeg,
                    Limb::RightLeg,
                ]
            } else {
                &[Limb::Trunk, Limb::LeftLeg, Limb::RightLeg]
            };
            let (limb, near) = sk.nearest_of(limbs, mid, tie)?;
            match limb {
                Limb::LeftArm | Limb::RightArm => {
                    let cuff = if limb == Limb::LeftArm {
                        CurveName::LeftCuff
                    } else {
                        CurveName::RightCuff
                    };
                    (cuff_place(g, &near) && dot(normal(), near.direction) >= ctx.cos_background)
                        .then_some((cuff, true))
                }
                _ => faces_down(ctx.cos_background).then_some((hem_of(g), true)),
            }
        }
        (false, Kind::Leg | Kind::Shoe) => {
            if g == GarmentType::Skirt {
                return faces_down(ctx.cos_other).then_some((CurveName::BottomCurve, false));
            }
            let (limb, _) = sk.nearest_of(&[Limb::LeftLeg, Limb::RightLeg], mid, tie)?;
            let name = if limb == Limb::LeftLeg {
                CurveName::LeftPant
            } else {
                CurveName::RightPant
            };
            faces_along(ctx.cos_other, limb).then_some((name, false))
        }
        (false, Kind::Background) => {
            if g == GarmentType::Skirt {
                return faces_down(ctx.cos_background).then_some((CurveName::BottomCurve, true));
            }
            let (limb, _) = sk.nearest_of(&[Limb::LeftLeg, Limb::RightLeg], mid, tie)?;
            let name = if limb == Limb::LeftLeg {
                CurveName::LeftPant
            } else {
                CurveName::RightPant
            };
            faces_along(ctx.cos_background, limb).then_some((name, true))
        }
        (false, Kind::Head | Kind::UpperCloth) => (!ctx.has_upper
            && dot(normal(), sk.down) <= -ctx.cos_other)
            .then_some((CurveName::UpperBottom, false)),
        (false, Kind::Arm | Kind::LowerCloth) => None,
    }
}

/// The garment's projected template curve nearest a background or skin crack, within reach. Hems and
/// waists are left to their rules: facing down the body says more than a template whose length is
/// not the garment's. The end of a sleeve or trouser leg must
/// not face back up the limb, or the tube's sides near a template rim that sits too high would join it.
fn from_prior(
    ctx: &Context<'_>,
    g: GarmentType,
    mid: [f32; 2],
    normal: &dyn Fn() -> [f32; 2],
) -> Option<CurveName> {
    let curve = ctx
        .prior
        .iter()
        .filter(|c| c.garment == g && !matches!(c.curve, CurveName::UpperBottom | CurveName::BottomCurve))
        .map(|c| (c.curve, c.distance_within(mid, ctx.prior_reach)))
        .filter(|&(_, d)| d <= ctx.prior_reach)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(c, _)| c)?;
    let limb = match curve {
        CurveName::LeftCuff if sleeved(g) => Some(Limb::LeftArm),
        CurveName::RightCuff if sleeved(g) => Some(Limb::RightArm),
        CurveName::LeftPant => Some(Limb::LeftLeg),
        CurveName::RightPant => Some(Limb::RightLeg),
        _ => None,
    };
    match limb {
        Some(limb) => {
            let along = ctx.skeleton.nearest(limb, mid).direction;
            (dot(normal(), along) >= ctx.cos_prior_tube).then_some(curve)
        }
        None => Some(curve),
    }
}

/// Skin (head and arm labels) 4-connected to the head: where the neckline is. The armhole's skin and a
/// sleeve's arm are cut off from it by the garment, which is how a neckline is told from an armhole
/// where the two overlap in the image (a side view) and the joints cannot. The head is the skin around
/// the projected head and neck joints, else the largest region holding face labels.
fn head_skin(labels: &[u8], w: usize, h: usize, kind: &[Kind; 256], skeleton: &Skeleton) -> Vec<bool> {
    let skin = |l: u8| matches!(kind[l as usize], Kind::Head | Kind::Arm);
    let mut head = vec![false; w * h];
    let mut seeds: Vec<usize> = Vec::new();
    for j in skeleton.head_points() {
        if !(j[0].is_finite() && j[1].is_finite()) {
            continue;
        }
        let (cx, cy) = (j[0].round() as i64, j[1].round() as i64);
        for dy in -2..=2 {
            for dx in -2..=2 {
                let (x, y) = (cx + dx, cy + dy);
                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                    let i = y as usize * w + x as usize;
                    if skin(labels[i]) {
                        seeds.push(i);
                    }
                }
            }
        }
    }
    let flood = |seeds: &[usize], out: &mut Vec<bool>| -> usize {
        let mut stack: Vec<usize> = seeds.iter().copied().filter(|&i| !out[i]).collect();
        for &i in &stack {
            out[i] = true;
        }
        let mut n = 0;
        while let Some(i) = stack.pop() {
            n += 1;
            for j in neighbours4(i, w, h).into_iter().flatten() {
                if !out[j] && skin(labels[j]) {
                    out[j] = true;
                    stack.push(j);
                }
            }
        }
        n
    };
    if !seeds.is_empty() {
        flood(&seeds, &mut head);
        return head;
    }
    // No joint lands on skin: the largest skin region with a face pixel.
    let mut seen = vec![false; w * h];
    let mut best: Option<(usize, usize)> = None;
    for i in 0..w * h {
        if !seen[i] && kind[labels[i] as usize] == Kind::Head {
            let n = flood(&[i], &mut seen);
            if best.is_none_or(|(_, m)| n > m) {
                best = Some((i, n));
            }
        }
    }
    if let Some((i, _)) = best {
        flood(&[i], &mut head);
    }
    head
}

/// A label map, row-major, `w` by `h`.
pub(crate) struct LabelMap<'a> {
    pub labels: &'a [u8],
    pub w: usize,
    pub h: usize,
}

/// Every named boundary crack of the outfit's garments in a cleaned label map.
pub(crate) fn boundary_edges(
    map: &LabelMap<'_>,
    scheme: LabelScheme,
    outfit: &[GarmentType],
    skeleton: &Skeleton,
    prior: &[PriorCurve],
    options: &ExtractOptions,
) -> Vec<Edge> {
    let (labels, w, h) = (map.labels, map.w, map.h);
    // Per label: the outfit garment that owns it (the first listed), and its kind to the others.
    let mut owner: [Option<GarmentType>; 256] = [None; 256];
    let mut kind = [Kind::Ignore; 256];
    for l in 0..=255u8 {
        kind[l as usize] = kind_of(scheme.part(l));
    }
    let mut inside: Vec<[bool; 256]> = Vec::new();
    for &g in outfit {
        let mut set = [false; 256];
        for l in scheme.garment_labels(g) {
            set[l as usize] = true;
            if owner[l as usize].is_none() {
                owner[l as usize] = Some(g);
            }
        }
        inside.push(set);
    }
    let garment_index = |g: GarmentType| outfit.iter().position(|&o| o == g).unwrap_or(0);
    let mut ctx = Context {
        labels,
        w,
        h,
        skeleton,
        options,
        cos_other: options.max_angle_deg.to_radians().cos(),
        cos_background: options.max_background_angle_deg.to_radians().cos(),
        has_upper: outfit.iter().any(|g| !g.is_bottom()),
        prior: Vec::new(),
        prior_reach: options.prior_reach_ratio * skeleton.torso_px,
        cos_prior_tube: PRIOR_TUBE_END_DEG.to_radians().cos(),
    };
    let corner = |x: usize, y: usize| (y * (w + 1) + x) as u32;
    let head = head_skin(labels, w, h, &kind, skeleton);
    let mut edges = Vec::new();
    // Silhouette cracks no rule names wait for the prior, registered to the named cracks first.
    let mut pending: Vec<(GarmentType, [u32; 2], [f32; 2], bool)> = Vec::new();
    let mut consider = |a: (usize, usize), b: (usize, usize), corners: [u32; 2], mid: [f32; 2]| {
        let (la, lb) = (labels[a.1 * w + a.0], labels[b.1 * w + b.0]);
        for (own, there, far) in [(la, lb, b), (lb, la, a)] {
            let Some(g) = owner[own as usize] else {
                continue;
            };
            if owner[there as usize] == Some(g) {
                continue;
            }
            let set = &inside[garment_index(g)];
            let normal = || ctx.normal(mid, set);
            let other = match owner[there as usize] {
                Some(o) if o.is_bottom() => Kind::LowerCloth,
                Some(_) => Kind::UpperCloth,
                None => kind[there as usize],
            };
            let on_head = head[far.1 * w + far.0];
            let named = classify(&ctx, g, other, on_head, mid, &normal);
            if named.is_none()
                && !prior.is_empty()
                && matches!(other, Kind::Background | Kind::Head | Kind::Arm)
            {
                pending.push((g, corners, mid, other == Kind::Background));
            }
            if let Some((curve, background)) = named {
                let free = background && curve == CurveName::BottomCurve && hangs(g);
                edges.push(Edge {
                    curve,
                    garment: g,
                    background,
                    free,
                    corners,
                    mid,
                });
            }
        }
    };
    for y in 0..h {
        for x in 0..w {
            let l = labels[y * w + x];
            // Right neighbour: a vertical crack at x + 0.5 between corners (x+1, y) and (x+1, y+1).
            if x + 1 < w && labels[y * w + x + 1] != l {
                consider(
                    (x, y),
                    (x + 1, y),
                    [corner(x + 1, y), corner(x + 1, y + 1)],
                    [x as f32 + 0.5, y as f32],
                );
            }
            // Lower neighbour: a horizontal crack at y + 0.5 between corners (x, y+1) and (x+1, y+1).
            if y + 1 < h && labels[(y + 1) * w + x] != l {
                consider(
                    (x, y),
                    (x, y + 1),
                    [corner(x, y + 1), corner(x + 1, y + 1)],
                    [x as f32, y as f32 + 0.5],
                );
            }
        }
    }
    let reach = ctx.prior_reach;
    ctx.prior = prior
        .iter()
        .map(|c| {
            let observed: Vec<[f32; 2]> = edges
                .iter()
                .filter(|e| e.curve == c.curve && !e.background)
                .map(|e| e.mid)
                .collect();
            c.registered(&observed, PRIOR_REGISTER_REACH * reach, PRIOR_SHIFT_LIMIT * reach)
        })
        .collect();
    for (g, corners, mid, background) in pending {
        let set = &inside[garment_index(g)];
        if let Some(curve) = from_prior(&ctx, g, mid, &|| ctx.normal(mid, set)) {
            edges.push(Edge {
                curve,
                garment: g,
                background,
                free: false,
                corners,
                mid,
            });
        }
    }
    // A crack beside a stretch of its own garment's curve that the posed templates hide is the outline
    // of whatever hides it (a shoulder's top seen from below, not the neckline behind it). Not for a
    // hanging hem: the posed template tube hangs only roughly, and the knees poke through its front.
    edges.retain(|e| {
        hangs(e.garment) && e.curve == CurveName::BottomCurve
            || !ctx
                .prior
                .iter()
                .any(|c| c.garment == e.garment && c.curve == e.curve && c.hidden_near(e.mid, reach))
    });
    edges
}
