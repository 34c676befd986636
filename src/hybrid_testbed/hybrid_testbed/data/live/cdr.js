// Little CDR (XCDR1) reader for the feed's ROS 2 messages (docs/live.md): sensor_msgs/JointState,
// geometry_msgs/AccelStamped, diagnostic_msgs/DiagnosticArray, std_msgs/String. Alignment is relative to the
// byte after the 4-byte encapsulation header.
"use strict";
class CdrReader {
  constructor(buf) {
    this.view = new DataView(buf.buffer, buf.byteOffset, buf.byteLength);
    this.little = (this.view.getUint8(1) & 1) === 1;
    this.off = 4;
  }
  align(n) { const r = (this.off - 4) % n; if (r) this.off += n - r; }
  u8() { return this.view.getUint8(this.off++); }
  i32() { this.align(4); const v = this.view.getInt32(this.off, this.little); this.off += 4; return v; }
  u32() { this.align(4); const v = this.view.getUint32(this.off, this.little); this.off += 4; return v; }
  f64() { this.align(8); const v = this.view.getFloat64(this.off, this.little); this.off += 8; return v; }
  str() {
    const n = this.u32();
    const bytes = new Uint8Array(this.view.buffer, this.view.byteOffset + this.off, Math.max(0, n - 1));
    this.off += n;
    return new TextDecoder().decode(bytes);
  }
  seq(read) { const n = this.u32(); const out = []; for (let i = 0; i < n; i++) out.push(read()); return out; }
  f64seq() { const n = this.u32(); const out = []; for (let i = 0; i < n; i++) out.push(this.f64()); return out; }
  header() { const sec = this.i32(); const nsec = this.u32(); return { stamp: sec + nsec * 1e-9, frame_id: this.str() }; }
}
const CDR_DECODERS = {
  "sensor_msgs/msg/JointState": (r) => ({ header: r.header(), name: r.seq(() => r.str()), position: r.f64seq(),
                                          velocity: r.f64seq(), effort: r.f64seq() }),
  "geometry_msgs/msg/AccelStamped": (r) => ({ header: r.header(),
    accel: { linear: { x: r.f64(), y: r.f64(), z: r.f64() }, angular: { x: r.f64(), y: r.f64(), z: r.f64() } } }),
  "diagnostic_msgs/msg/DiagnosticArray": (r) => ({ header: r.header(), status: r.seq(() => ({
    level: r.u8(), name: r.str(), message: r.str(), hardware_id: r.str(),
    values: r.seq(() => ({ key: r.str(), value: r.str() })) })) }),
  "std_msgs/msg/String": (r) => ({ data: r.str() }),
};
function decodeCdr(schemaName, bytes) {
  const dec = CDR_DECODERS[schemaName];
  return dec ? dec(new CdrReader(bytes)) : null;
}
