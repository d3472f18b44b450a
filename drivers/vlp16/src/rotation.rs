//! Rotation assembly into a preallocated organized cloud.
//!
//! A rotation is 16 rings × columns, a column being one firing sequence
//! (the ros-drivers "organized cloud" layout), with two return slots per
//! cell for dual-return mode. Later stages rely on the layout: the virtual
//! 2D scan walks columns, and SQME pairs the same (ring, column) cell of
//! consecutive rotations.
//!
//! Rotations are cut where the azimuth, measured from the configured cut
//! angle, decreases: at block granularity (VeloView's rule for a 0° cut) or
//! at firing-sequence granularity. Packet loss is detected from the device
//! timestamps (1327.104 µs apart in single-return mode, 663.552 µs in dual)
//! and counted per rotation; a rotation with loss, without a cut at both
//! ends, or that overflowed its columns is flagged incomplete.

use serde::{Deserialize, Serialize};

use crate::decode::{
    Decoder, FIRING_US, PACKET_US_DUAL, PACKET_US_SINGLE, Point, ReturnType, SEQUENCE_US,
};
use crate::packet::{BLOCKS, DataPacket, LASERS};

/// Where a rotation may be cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CutGranularity {
    /// At the first block whose azimuth passes the cut angle.
    #[default]
    Block,
    /// At the first firing sequence whose azimuth passes it.
    Sequence,
    /// At the first point whose interpolated azimuth passes it (Nebula).
    Point,
}

/// Assembly settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AssemblerConfig {
    /// Cut azimuth, degrees.
    pub cut_angle_deg: f64,
    /// Block or firing-sequence granularity.
    pub granularity: CutGranularity,
    /// Columns preallocated per rotation; 4096 holds one rotation at the
    /// slowest 300 rpm (3618 sequences) with margin.
    pub max_columns: usize,
}

impl Default for AssemblerConfig {
    fn default() -> Self {
        AssemblerConfig {
            cut_angle_deg: 0.0,
            granularity: CutGranularity::Block,
            max_columns: 4096,
        }
    }
}

/// One cell of the organized cloud.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct Cell {
    /// Metres.
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Metres.
    pub z: f32,
    /// µs after the rotation's first firing.
    pub time_offset_us: f32,
    /// Reflectivity.
    pub intensity: u8,
    /// Ring (0 = lowest).
    pub ring: u8,
    /// [`crate::decode::ReturnType`] as u8; 0 = empty cell.
    pub return_type: u8,
    /// Whether the cell holds a return.
    pub valid: bool,
}

/// Time of a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RotationStamp {
    /// Device timestamp of the first packet, µs past the hour.
    pub device_us_past_hour: u32,
    /// Host receive time of the first packet, ns since the Unix epoch.
    pub host_ns: i64,
    /// Device time of the first firing, ns since the Unix epoch: the hour
    /// resolved against the host clock, or against GPS time once
    /// [`Assembler::set_reference_offset_ns`] is given one (PPS locked).
    pub device_ns: i64,
}

/// An organized cloud, preallocated once and reused.
#[derive(Debug, Clone)]
pub struct Rotation {
    cells: Vec<Cell>,
    column_azimuth: Vec<f32>,
    max_columns: usize,
    columns: usize,
    points: usize,
    /// Sequence number of this rotation since the assembler started.
    pub seq: u64,
    /// When it started.
    pub stamp: RotationStamp,
    /// Packets that contributed.
    pub packets: u32,
    /// Packets missing according to the timestamps.
    pub lost_packets: u32,
    /// Points that did not fit (more columns than preallocated).
    pub overflow_points: u32,
    /// Cut at both ends, no loss, no overflow.
    pub complete: bool,
    started_at_cut: bool,
}

/// Return slots per cell.
pub const SLOTS: usize = 2;

impl Rotation {
    /// A copy of what the rotation holds, its used columns only: what a
    /// consumer keeps. `clone` copies the whole preallocated grid (4096
    /// columns, 3 MB) where a 600 rpm rotation uses about 1800; the copy
    /// has no room to grow.
    pub fn snapshot(&self) -> Rotation {
        let used = self.columns();
        Rotation {
            cells: self.cells[..used * LASERS * SLOTS].to_vec(),
            column_azimuth: self.column_azimuth[..used].to_vec(),
            max_columns: used,
            columns: used,
            points: self.points,
            seq: self.seq,
            stamp: self.stamp,
            packets: self.packets,
            lost_packets: self.lost_packets,
            overflow_points: self.overflow_points,
            complete: self.complete,
            started_at_cut: self.started_at_cut,
        }
    }

    /// A rotation with room for `max_columns` columns.
    pub fn new(max_columns: usize) -> Rotation {
        Rotation {
            cells: vec![Cell::default(); max_columns * LASERS * SLOTS],
            column_azimuth: vec![0.0; max_columns],
            max_columns,
            columns: 0,
            points: 0,
            seq: 0,
            stamp: RotationStamp::default(),
            packets: 0,
            lost_packets: 0,
            overflow_points: 0,
            complete: false,
            started_at_cut: false,
        }
    }

    /// Starts over. Cells are not cleared here: a column is cleared when
    /// the next rotation grows into it ([`Rotation::grow`]), in cache just
    /// before its cells are written, instead of a separate pass over the
    /// whole 1.2 MB grid (it was 19 % of the instructions decoding a long
    /// capture; a one-rotation benchmark never saw it, the grid stayed in
    /// cache).
    fn reset(&mut self) {
        self.columns = 0;
        self.points = 0;
        self.packets = 0;
        self.lost_packets = 0;
        self.overflow_points = 0;
        self.complete = false;
        self.started_at_cut = false;
    }

    /// Makes columns up to `col` (inclusive) part of the rotation, each
    /// cleared of the previous rotation's cells.
    fn grow(&mut self, col: usize) {
        let from = self.columns * LASERS * SLOTS;
        let to = (col + 1) * LASERS * SLOTS;
        if let Some(cells) = self.cells.get_mut(from..to) {
            cells.fill(Cell::default());
        }
        self.columns = col + 1;
    }

    /// Columns used.
    pub fn columns(&self) -> usize {
        self.columns.min(self.max_columns)
    }

    /// Valid returns stored.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Azimuth (0.01°) of a column's first firing.
    pub fn column_azimuth(&self, column: usize) -> Option<f32> {
        (column < self.columns()).then(|| self.column_azimuth[column])
    }

    /// The cell at (ring, column, slot); slot 1 holds the second return of
    /// a dual pair.
    pub fn cell(&self, ring: usize, column: usize, slot: usize) -> Option<&Cell> {
        if ring >= LASERS || column >= self.columns() || slot >= SLOTS {
            return None;
        }
        self.cells.get((column * LASERS + ring) * SLOTS + slot)
    }

    /// A column's cells, ring by ring, [`SLOTS`] per ring (valid or not);
    /// empty past the used columns. For loops over whole columns without
    /// a bounds check per cell.
    pub fn column_cells(&self, column: usize) -> &[Cell] {
        if column >= self.columns() {
            return &[];
        }
        let n = LASERS * SLOTS;
        self.cells.get(column * n..(column + 1) * n).unwrap_or(&[])
    }

    /// Every valid cell in firing order (column, then laser id, then
    /// slot): the order of the packets themselves, as VeloView lists points.
    pub fn iter_firing_order(&self) -> impl Iterator<Item = &Cell> + '_ {
        let rings = crate::calib::Model::Vlp16.rings();
        (0..self.columns()).flat_map(move |col| {
            rings.into_iter().flat_map(move |ring| {
                (0..SLOTS).filter_map(move |slot| {
                    self.cells
                        .get((col * LASERS + ring as usize) * SLOTS + slot)
                        .filter(|c| c.valid)
                })
            })
        })
    }

    /// Every valid cell, column by column.
    pub fn iter(&self) -> impl Iterator<Item = &Cell> + '_ {
        self.cells[..self.columns() * LASERS * SLOTS]
            .iter()
            .filter(|c| c.valid)
    }
}

/// Assembly statistics since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct AssemblyStats {
    /// Data packets pushed.
    pub packets: u64,
    /// Rotations emitted.
    pub rotations: u64,
    /// Packets missing according to the timestamps.
    pub lost_packets: u64,
}

/// Cuts the packet stream into rotations, double-buffered so that a
/// finished rotation is handed out by reference without copying.
///
/// Columns are counted in firing sequences since the rotation's first one,
/// including the sequences of lost packets, so that a column keeps its
/// azimuth even across a gap.
#[derive(Debug)]
pub struct Assembler {
    cfg: AssemblerConfig,
    cut: f32,
    current: Rotation,
    finished: Rotation,
    last_rel: Option<f32>,
    last_ts: Option<u32>,
    /// Return mode of the previous packet (dual or not).
    last_dual: Option<bool>,
    /// Global index of the current packet's first firing sequence.
    packet_base: u64,
    /// Global index of the current rotation's first firing sequence.
    rotation_start: u64,
    /// Device time of the rotation's first firing: packet timestamp and
    /// offset inside that packet.
    t0: (u32, f32),
    reference_offset_ns: i64,
    stats: AssemblyStats,
    next_seq: u64,
    /// Tests compare the block fast path with the general one.
    general_only: bool,
}

impl Assembler {
    /// Preallocates two rotations.
    pub fn new(cfg: AssemblerConfig) -> Assembler {
        let cut = (cfg.cut_angle_deg.rem_euclid(360.0) * 100.0) as f32;
        Assembler {
            cfg,
            cut,
            current: Rotation::new(cfg.max_columns),
            finished: Rotation::new(cfg.max_columns),
            last_rel: None,
            last_ts: None,
            last_dual: None,
            packet_base: 0,
            rotation_start: 0,
            t0: (0, 0.0),
            reference_offset_ns: 0,
            stats: AssemblyStats::default(),
            next_seq: 0,
            general_only: false,
        }
    }

    /// The offset from the host clock to the time reference used to
    /// resolve the device's hour (e.g. NMEA time − host time while PPS is
    /// locked); 0 resolves against the host clock.
    pub fn set_reference_offset_ns(&mut self, offset_ns: i64) {
        self.reference_offset_ns = offset_ns;
    }

    /// Totals since start.
    pub fn stats(&self) -> AssemblyStats {
        self.stats
    }

    /// An empty rotation of the assembler's capacity, to leave in place of
    /// one taken whole ([`Assembler::push_mut`]).
    pub fn spare(&self) -> Rotation {
        Rotation::new(self.cfg.max_columns)
    }

    /// Adds one packet; `on_rotation` is called for every rotation the
    /// packet completes (normally zero or one).
    pub fn push(
        &mut self,
        decoder: &Decoder,
        p: &DataPacket,
        host_ns: i64,
        on_rotation: &mut impl FnMut(&Rotation),
    ) {
        self.push_mut(decoder, p, host_ns, &mut |r: &mut Rotation| on_rotation(r));
    }

    /// [`Assembler::push`] handing the finished rotation out mutably, so
    /// that a consumer who keeps it can take it whole and leave a spare
    /// in its place (`std::mem::replace(r, spare)`, the spare one it is
    /// done with or [`Assembler::spare`]) instead of copying it
    /// ([`Rotation::snapshot`], a megabyte a rotation).
    pub fn push_mut(
        &mut self,
        decoder: &Decoder,
        p: &DataPacket,
        host_ns: i64,
        on_rotation: &mut impl FnMut(&mut Rotation),
    ) {
        self.stats.packets += 1;
        let dual = p.return_mode().is_dual();
        // A return mode changed mid-stream (the sensor's web page allows
        // it) changes how many firing sequences a packet holds, so the
        // column indices of the two modes cannot be joined: the rotation in
        // progress ends there (incomplete) and continuity starts over. The
        // fuzzer found the index underflow this used to cause.
        if self.last_dual.is_some_and(|d| d != dual) {
            self.flush_mut(on_rotation);
        }
        self.last_dual = Some(dual);
        let seqs: u64 = if dual { 12 } else { 24 };
        let ts = p.timestamp_us();
        if let Some(prev) = self.last_ts {
            let lost = lost_between(prev, ts, dual);
            self.current.lost_packets += lost;
            self.stats.lost_packets += lost as u64;
            self.packet_base += seqs * (1 + lost as u64);
        }
        self.last_ts = Some(ts);
        if self.current.packets == 0 {
            self.start_rotation(self.packet_base, ts, 0.0, host_ns, false);
        }
        self.current.packets += 1;
        let base = self.packet_base;
        // Time of this packet's timestamp after the rotation's first firing;
        // recomputed only when a cut moves the origin.
        let mut packet_offset = us_between(self.t0.0, ts) as f32 - self.t0.1;
        if !dual && self.cfg.granularity == CutGranularity::Block && !self.general_only {
            self.push_single_blocks(decoder, p, base, ts, host_ns, packet_offset, on_rotation);
            return;
        }
        decoder.decode(p, |pt| {
            let firing_block = if dual { pt.block / 2 } else { pt.block } as u64;
            let g = base + firing_block * 2 + pt.sequence as u64;
            let pair_start = !dual || pt.block % 2 == 0;
            let check = pair_start
                && match self.cfg.granularity {
                    CutGranularity::Block => pt.laser == 0 && pt.sequence == 0,
                    CutGranularity::Sequence => pt.laser == 0,
                    CutGranularity::Point => true,
                };
            if check {
                let rel = (pt.azimuth - self.cut).rem_euclid(36000.0);
                if self.last_rel.is_some_and(|l| rel < l) {
                    self.finish(on_rotation);
                    self.start_rotation(g, ts, pt.time_offset_us, host_ns, true);
                    self.current.packets = 1;
                    packet_offset = -pt.time_offset_us;
                }
                self.last_rel = Some(rel);
            }
            // Never before the rotation's start; if it were, the point
            // cannot be placed (counted as overflow by `store`).
            let col = g
                .checked_sub(self.rotation_start)
                .map_or(usize::MAX, |c| c as usize);
            self.store(col, packet_offset + pt.time_offset_us, pt, dual);
        });
    }

    /// The common case of [`Assembler::push`] (one return per firing, cuts
    /// at block granularity), block by block straight into the cells: one
    /// cut check and one column test per firing sequence instead of per
    /// channel, no [`Point`] built. The same results as the general path
    /// (`fast_path_matches_the_general_path`); it makes decoding a long
    /// capture about twice as fast.
    #[allow(clippy::too_many_arguments)]
    fn push_single_blocks(
        &mut self,
        decoder: &Decoder,
        p: &DataPacket,
        base: u64,
        ts: u32,
        host_ns: i64,
        mut packet_offset: f32,
        on_rotation: &mut impl FnMut(&mut Rotation),
    ) {
        let return_type = if p.return_mode() == crate::packet::ReturnMode::Last {
            ReturnType::Last
        } else {
            ReturnType::Strongest
        } as u8;
        let (az_base, deltas) = decoder.block_azimuths(p, false);
        let mut azs = [0f32; crate::packet::CHANNELS];
        for b in 0..BLOCKS {
            let blk = p.block(b);
            decoder.block_channel_azimuths((az_base[b], deltas[b]), &mut azs);
            let rel = (azs[0] - self.cut).rem_euclid(36000.0);
            let g0 = base + b as u64 * 2;
            if self.last_rel.is_some_and(|l| rel < l) {
                let offset = SEQUENCE_US * (2 * b) as f32;
                self.finish(on_rotation);
                self.start_rotation(g0, ts, offset, host_ns, true);
                self.current.packets = 1;
                packet_offset = -offset;
            }
            self.last_rel = Some(rel);
            for seq in 0..2 {
                let col = (g0 + seq as u64)
                    .checked_sub(self.rotation_start)
                    .map_or(usize::MAX, |c| c as usize);
                let r = &mut self.current;
                if col >= r.max_columns {
                    for laser in 0..LASERS {
                        r.overflow_points +=
                            u32::from(decoder.raw_distance(blk, seq * LASERS + laser).1);
                    }
                    continue;
                }
                if col >= r.columns {
                    r.grow(col);
                    r.column_azimuth[col] = azs[seq * LASERS];
                }
                let Some(cells) = r
                    .cells
                    .get_mut(col * LASERS * SLOTS..(col + 1) * LASERS * SLOTS)
                else {
                    continue;
                };
                let mut stored = 0;
                for laser in 0..LASERS {
                    let c = seq * LASERS + laser;
                    let (raw, valid) = decoder.raw_distance(blk, c);
                    if !valid {
                        continue;
                    }
                    let ([x, y, z], _) = decoder.xyz(raw, laser, azs[c % crate::packet::CHANNELS]);
                    let ring = decoder.ring(laser);
                    if let Some(cell) = cells.get_mut(ring as usize * SLOTS) {
                        *cell = Cell {
                            x,
                            y,
                            z,
                            time_offset_us: packet_offset
                                + (SEQUENCE_US * (2 * b + seq) as f32 + FIRING_US * laser as f32),
                            intensity: Decoder::intensity(blk, c),
                            ring,
                            return_type,
                            valid: true,
                        };
                        stored += 1;
                    }
                }
                r.points += stored;
            }
        }
    }

    fn start_rotation(&mut self, g: u64, ts: u32, offset_us: f32, host_ns: i64, at_cut: bool) {
        self.rotation_start = g;
        self.t0 = (ts, offset_us);
        let device_us_past_hour = ((ts as u64 + offset_us as u64) % 3_600_000_000) as u32;
        self.current.stamp = RotationStamp {
            device_us_past_hour,
            host_ns,
            device_ns: crate::time::resolve(
                device_us_past_hour,
                host_ns + self.reference_offset_ns,
            ),
        };
        self.current.started_at_cut = at_cut;
    }

    fn store(&mut self, col: usize, time_offset_us: f32, pt: &Point, dual: bool) {
        let r = &mut self.current;
        if col >= r.max_columns {
            if pt.valid {
                r.overflow_points += 1;
            }
            return;
        }
        if pt.laser == 0 && col >= r.columns {
            r.grow(col);
            r.column_azimuth[col] = pt.azimuth;
        }
        if !pt.valid {
            return;
        }
        // The second distinct return of a dual pair (odd block) goes to slot
        // 1. (In single-return mode every block is a firing of its own and
        // slot 0 it is; the odd blocks once went to slot 1, leaving half the
        // columns' slot 0 empty. The block fast path's equivalence test
        // found it.)
        let slot =
            usize::from(dual && pt.block % 2 == 1 && pt.return_type == ReturnType::Strongest as u8);
        let i = (col * LASERS + pt.ring as usize) * SLOTS + slot;
        let Some(cell) = r.cells.get_mut(i) else {
            return;
        };
        *cell = Cell {
            x: pt.x,
            y: pt.y,
            z: pt.z,
            time_offset_us,
            intensity: pt.intensity,
            ring: pt.ring,
            return_type: pt.return_type,
            valid: true,
        };
        r.points += 1;
    }

    fn finish(&mut self, on_rotation: &mut impl FnMut(&mut Rotation)) {
        let r = &mut self.current;
        r.complete = r.started_at_cut && r.lost_packets == 0 && r.overflow_points == 0;
        r.seq = self.next_seq;
        self.next_seq += 1;
        std::mem::swap(&mut self.current, &mut self.finished);
        self.stats.rotations += 1;
        on_rotation(&mut self.finished);
        self.current.reset();
    }

    /// Emits the partial rotation in progress (end of a file), if any, and
    /// forgets the stream's continuity.
    pub fn flush(&mut self, on_rotation: &mut impl FnMut(&Rotation)) {
        self.flush_mut(&mut |r: &mut Rotation| on_rotation(r));
    }

    /// [`Assembler::flush`] handing the rotation out mutably (see
    /// [`Assembler::push_mut`]).
    pub fn flush_mut(&mut self, on_rotation: &mut impl FnMut(&mut Rotation)) {
        if self.current.packets > 0 {
            // Never complete: nothing closed it at the cut angle.
            self.current.started_at_cut = false;
            self.finish(on_rotation);
        }
        self.last_rel = None;
        self.last_ts = None;
    }
}

/// µs from `a` to `b`, both past the hour, across an hour rollover.
pub fn us_between(a: u32, b: u32) -> i64 {
    let d = b as i64 - a as i64;
    if d < -1_800_000_000 {
        d + 3_600_000_000
    } else {
        d
    }
}

/// Packets missing between two consecutive timestamps.
pub fn lost_between(prev: u32, ts: u32, dual: bool) -> u32 {
    let period = if dual {
        PACKET_US_DUAL
    } else {
        PACKET_US_SINGLE
    };
    let d = us_between(prev, ts) as f64;
    if d <= period * 1.5 {
        return 0;
    }
    ((d / period).round() as u32).saturating_sub(1)
}

#[cfg(test)]
mod tests;
