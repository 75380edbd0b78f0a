// SPDX-License-Identifier: BSD-3-Clause
// Decodes live ballchain channels the way lcm-spy does: lcm.spy.LCMTypeDatabase
// scans the class path (our jar), maps each message's fingerprint to its
// class, and the class decodes the bytes. Exits 0 once RAW, SHAPE, STATUS and
// TRUTH of PREFIX have each been decoded, 1 after SECONDS without that or when
// a message lacks a field of protocol 2's types (raw_field_t.sample_utime,
// status_t.samples_saturated) or RAW's sample times are not just before the
// frame's close.
//   java -cp lcm.jar:ballchain_lcmtypes.jar:. SpyTypesCheck URL PREFIX SECONDS
import java.io.DataInput;
import java.lang.reflect.Field;
import java.util.Arrays;
import java.util.Map;
import java.util.concurrent.ConcurrentHashMap;
import lcm.lcm.LCM;
import lcm.lcm.LCMDataInputStream;
import lcm.lcm.LCMSubscriber;
import lcm.spy.LCMTypeDatabase;

public class SpyTypesCheck implements LCMSubscriber {
  private final LCMTypeDatabase types = new LCMTypeDatabase();
  private final String prefix;
  final Map<String, String> decoded = new ConcurrentHashMap<>();
  volatile String problem = null;

  SpyTypesCheck(String prefix) { this.prefix = prefix; }

  public void messageReceived(LCM lcm, String channel, LCMDataInputStream ins) {
    try {
      if (!channel.startsWith(prefix) || decoded.containsKey(channel)) return;
      byte[] data = new byte[ins.available()];
      ins.readFully(data);
      long fingerprint = 0;
      for (int i = 0; i < 8; i++) fingerprint = (fingerprint << 8) | (data[i] & 0xff);
      Class<?> cls = types.getClassByFingerprint(fingerprint);
      if (cls == null) {
        System.out.println(channel + ": no class for fingerprint " + Long.toHexString(fingerprint));
        return;
      }
      Object o = cls.getConstructor(DataInput.class).newInstance(new LCMDataInputStream(data, 0, data.length));
      StringBuilder sb = new StringBuilder(channel + " -> " + cls.getName() + ":");
      for (Field f : cls.getFields()) {
        if (java.lang.reflect.Modifier.isStatic(f.getModifiers())) continue;
        Object v = f.get(o);
        String s;
        if (v instanceof long[]) {
          s = Arrays.toString((long[]) v);
        } else if (v instanceof byte[]) {
          s = Arrays.toString((byte[]) v);
        } else {
          s = v != null && v.getClass().isArray() ? "[array]" : String.valueOf(v);
        }
        sb.append(' ').append(f.getName()).append('=').append(s);
      }
      if (channel.equals(prefix + "RAW")) checkRaw(cls, o);
      if (channel.equals(prefix + "STATUS")) cls.getField("samples_saturated").getLong(o);
      if (channel.equals(prefix + "SHAPE")) checkShape(cls, o);
      decoded.put(channel, sb.toString());
      System.out.println(sb);
    } catch (Exception e) {
      System.out.println(channel + ": decode failed: " + e);
    }
  }

  /** Each sensor's end of conversion lies within 10 ms before the frame's close. */
  private void checkRaw(Class<?> cls, Object o) throws Exception {
    long close = cls.getField("board_utime").getLong(o);
    long[] samples = (long[]) cls.getField("sample_utime").get(o);
    byte n = cls.getField("num_sensors").getByte(o);
    if (samples.length != n) problem = "RAW: " + samples.length + " sample times for " + n + " sensors";
    for (long t : samples) {
      if (close - t < 0 || close - t > 10000) problem = "RAW: sample_utime " + t + " vs board_utime " + close;
    }
  }

  /** The shape model's id and one value per parameter (and per std, rate). */
  private void checkShape(Class<?> cls, Object o) throws Exception {
    String model = (String) cls.getField("model").get(o);
    byte n = cls.getField("num_params").getByte(o);
    double[] params = (double[]) cls.getField("params").get(o);
    double[] std = (double[]) cls.getField("params_std").get(o);
    double[] rate = (double[]) cls.getField("params_rate").get(o);
    if (!"constant_curvature".equals(model) || n != 2 || params.length != n || std.length != n || rate.length != n) {
      problem = "SHAPE: model '" + model + "' with " + n + " params (" + params.length + ", " + std.length + ", " +
                rate.length + " values)";
    }
  }

  public static void main(String[] args) throws Exception {
    SpyTypesCheck check = new SpyTypesCheck(args[1]);
    LCM lcm = new LCM(args[0]);
    lcm.subscribe(".*", check);
    long end = System.currentTimeMillis() + (long) (1000 * Double.parseDouble(args[2]));
    String[] want = {"RAW", "SHAPE", "STATUS", "TRUTH"};
    while (System.currentTimeMillis() < end) {
      boolean all = true;
      for (String w : want) all &= check.decoded.containsKey(args[1] + w);
      if (check.problem != null) {
        System.out.println("bad message: " + check.problem);
        System.exit(1);
      }
      if (all) {
        System.out.println("all four channels decoded");
        System.exit(0);
      }
      Thread.sleep(50);
    }
    System.out.println("missing channels; decoded: " + check.decoded.keySet());
    System.exit(1);
  }
}
