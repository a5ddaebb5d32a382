//! Runs the real lcm-gen 1.3.1 on the same `.lcm` files and drives its C, Java and Python
//! output. Each language is prepared once per test binary (`OnceLock`), in a folder under
//! the target directory.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use lcmgen::{Dimension, MemberType, Primitive, Schema, Struct, TypeName};

/// Types lcm-gen 1.3.1's Java output cannot compile: it passes an int64_t length as an int.
pub const JAVA_UNSUPPORTED: &[&str] = &["fx.lengths_t"];

const LCM_JAR: &str = "/usr/share/java/lcm.jar";

pub fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// lcmtypes/*.lcm and the fixtures, with files declaring no package first: lcm-gen 1.3.1
/// keeps the previous file's `package` for a file that declares none.
pub fn lcm_files() -> Vec<PathBuf> {
    let mut files = lcmgen::lcm_files_in(manifest_dir()).expect("lcmtypes/*.lcm");
    files.extend(
        lcmgen::lcm_files_in(&manifest_dir().join("../crates/lcmgen/tests/fixtures"))
            .expect("fixtures"),
    );
    files.sort_by_key(|f| {
        let src = std::fs::read_to_string(f).expect("readable");
        let structs = lcmgen::parse(&f.display().to_string(), &src).expect("parses");
        structs.iter().all(|s| s.name.package.is_some())
    });
    files
}

pub fn schema() -> &'static Schema {
    static SCHEMA: OnceLock<Schema> = OnceLock::new();
    SCHEMA.get_or_init(|| Schema::from_files(&lcm_files()).expect("the .lcm files parse"))
}

/// Fails (never skips) when a tool the test needs is missing.
pub fn require_tool(name: &str, version_arg: &str, package: &str) {
    match Command::new(name)
        .arg(version_arg)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Ok(_) => {}
        Err(e) => panic!("this test needs `{name}` on PATH ({package}): {e}"),
    }
}

fn run(cmd: &mut Command) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Feeds `input` to a program and returns its standard output.
pub fn pipe(cmd: &mut Command, input: &str) -> String {
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let mut stdin = child.stdin.take().expect("piped");
    let input = input.to_owned();
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().expect("wait");
    writer
        .join()
        .expect("writer thread")
        .expect("write to child");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

/// lcm-gen's C, Java and Python output for all the files, generated once.
pub struct Generated {
    pub root: PathBuf,
}

pub fn generated() -> &'static Generated {
    static GEN: OnceLock<Generated> = OnceLock::new();
    GEN.get_or_init(|| {
        require_tool("lcm-gen", "--version", "Debian package liblcm-bin");
        let bin = std::env::current_exe().expect("test binary path");
        let name = bin
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("tests")
            .to_owned();
        // One folder per process: nextest runs every test in its own process, in parallel.
        let root = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("lcm-gen-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        for d in ["c", "java", "py"] {
            std::fs::create_dir_all(root.join(d)).expect("create output folders");
        }
        let mut cmd = Command::new("lcm-gen");
        cmd.args(["-c", "--c-no-pubsub", "--c-cpath"])
            .arg(root.join("c"))
            .arg("--c-hpath")
            .arg(root.join("c"));
        cmd.arg("-j").arg("--jpath").arg(root.join("java"));
        cmd.arg("-p").arg("--ppath").arg(root.join("py"));
        cmd.args(lcm_files());
        run(&mut cmd);
        Generated { root }
    })
}

pub fn c_name(t: &TypeName) -> String {
    match &t.package {
        Some(p) => format!("{}_{}", p.replace('.', "_"), t.name),
        None => t.name.clone(),
    }
}

fn c_base_type(ty: &MemberType) -> String {
    match ty {
        MemberType::Primitive(p) => match p {
            Primitive::Int8 | Primitive::Boolean => "int8_t",
            Primitive::Int16 => "int16_t",
            Primitive::Int32 => "int32_t",
            Primitive::Int64 => "int64_t",
            Primitive::Float => "float",
            Primitive::Double => "double",
            Primitive::String => "char*",
            Primitive::Byte => "uint8_t",
        }
        .to_owned(),
        MemberType::Struct(t) => c_name(t),
    }
}

fn c_size(d: &Dimension) -> String {
    match d {
        Dimension::Fixed { size, .. } => size.to_string(),
        Dimension::Variable { member } => format!("p->{member}"),
    }
}

fn c_dump_member(ty: &MemberType, dims: &[Dimension], expr: &str, k: usize, out: &mut String) {
    if k == dims.len() {
        out.push_str(&match ty {
            MemberType::Primitive(p) => match p {
                Primitive::Int8 => format!("printf(\"i%02x\", (unsigned)(uint8_t)({expr}));"),
                Primitive::Int16 => format!("printf(\"i%04x\", (unsigned)(uint16_t)({expr}));"),
                Primitive::Int32 => format!("printf(\"i%08x\", (unsigned)(uint32_t)({expr}));"),
                Primitive::Int64 => {
                    format!("printf(\"i%016llx\", (unsigned long long)(uint64_t)({expr}));")
                }
                Primitive::Byte => format!("printf(\"i%02x\", (unsigned)({expr}));"),
                Primitive::Boolean => format!("printf(({expr}) ? \"T\" : \"F\");"),
                Primitive::Float => format!("dump_f32({expr});"),
                Primitive::Double => format!("dump_f64({expr});"),
                Primitive::String => format!("dump_str({expr});"),
            },
            MemberType::Struct(t) => format!("dump_{}(&({expr}));", c_name(t)),
        });
        return;
    }
    let i = format!("i{k}");
    out.push_str(&format!(
        "printf(\"[\"); for (int {i} = 0; {i} < {}; {i}++) {{ if ({i}) printf(\",\"); ",
        c_size(&dims[k])
    ));
    c_dump_member(ty, dims, &format!("{expr}[{i}]"), k + 1, out);
    out.push_str(" } printf(\"]\");");
}

fn c_fill_member(ty: &MemberType, dims: &[Dimension], expr: &str, k: usize, out: &mut String) {
    if k == dims.len() {
        out.push_str(&match ty {
            MemberType::Primitive(p) => match p {
                Primitive::Int8 => format!("{expr} = (int8_t)next(g);"),
                Primitive::Int16 => format!("{expr} = (int16_t)next(g);"),
                Primitive::Int32 => format!("{expr} = (int32_t)next(g);"),
                Primitive::Int64 => format!("{expr} = (int64_t)next(g);"),
                Primitive::Byte => format!("{expr} = (uint8_t)next(g);"),
                Primitive::Boolean => format!("{expr} = (int8_t)(next(g) & 1);"),
                Primitive::Float => format!("{expr} = rand_f32(g);"),
                Primitive::Double => format!("{expr} = rand_f64(g);"),
                Primitive::String => format!("{expr} = rand_str(g);"),
            },
            MemberType::Struct(t) => format!("fill_{}(&({expr}), g);", c_name(t)),
        });
        return;
    }
    // lcm-gen's C uses pointers for every dimension of an array with a variable one.
    if dims.iter().any(|d| matches!(d, Dimension::Variable { .. })) {
        let stars = "*".repeat(dims.len() - k - 1);
        out.push_str(&format!(
            "{expr} = malloc(sizeof({}{stars}) * ({}) + 1); ",
            c_base_type(ty),
            c_size(&dims[k])
        ));
    }
    let i = format!("i{k}");
    out.push_str(&format!(
        "for (int {i} = 0; {i} < {}; {i}++) {{ ",
        c_size(&dims[k])
    ));
    c_fill_member(ty, dims, &format!("{expr}[{i}]"), k + 1, out);
    out.push_str(" }");
}

fn length_members(s: &Struct) -> Vec<&str> {
    s.members
        .iter()
        .flat_map(|m| &m.dims)
        .filter_map(|d| match d {
            Dimension::Variable { member } => Some(member.as_str()),
            Dimension::Fixed { .. } => None,
        })
        .collect()
}

/// A C program over lcm-gen's C code: `FP` prints every fingerprint, `RT type hex` decodes and
/// re-encodes a message and dumps it, `FILL type seed` fills a message with its own
/// pseudo-random values, encodes it and dumps it.
fn c_harness_source(schema: &Schema) -> String {
    let mut src = String::from(
        r#"#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stdint.h>
"#,
    );
    for s in schema.structs() {
        src.push_str(&format!("#include \"{}.h\"\n", c_name(&s.name)));
    }
    src.push_str(
        r#"
typedef struct { uint64_t s; } rng_t;
static uint64_t next(rng_t *g) {
    uint64_t z = (g->s += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}
static int64_t rand_len(rng_t *g) { uint64_t r = next(g) % 8; return r < 2 ? 0 : (int64_t)(r - 2); }
static float rand_f32(rng_t *g) {
    uint32_t b = (uint32_t)next(g); float f;
    if (((b >> 23) & 0xff) == 0xff) b &= ~(1u << 30);
    memcpy(&f, &b, 4); return f;
}
static double rand_f64(rng_t *g) {
    uint64_t b = next(g); double f;
    if (((b >> 52) & 0x7ff) == 0x7ff) b &= ~(1ULL << 62);
    memcpy(&f, &b, 8); return f;
}
static char *rand_str(rng_t *g) {
    int len = (int)(next(g) % 9); char *s = malloc(len + 1);
    for (int i = 0; i < len; i++) s[i] = (char)(1 + next(g) % 127);
    s[len] = 0; return s;
}
static void dump_f32(float f) { uint32_t b; memcpy(&b, &f, 4); printf("f%08x", (unsigned)b); }
static void dump_f64(double f) { uint64_t b; memcpy(&b, &f, 8); printf("f%016llx", (unsigned long long)b); }
static void dump_str(const char *s) { printf("s"); for (; *s; s++) printf("%02x", (unsigned)(unsigned char)*s); }
static void hex_out(const uint8_t *b, int n) { for (int i = 0; i < n; i++) printf("%02x", b[i]); }
static int unhex(const char *h, uint8_t *out) {
    int n = 0;
    for (; h[0] && h[1] && h[0] != '\n'; h += 2) { unsigned v; sscanf(h, "%2x", &v); out[n++] = (uint8_t)v; }
    return n;
}
"#,
    );
    for s in schema.structs() {
        let c = c_name(&s.name);
        src.push_str(&format!(
            "static void dump_{c}(const {c} *p);\nstatic void fill_{c}({c} *p, rng_t *g);\n"
        ));
    }
    for s in schema.structs() {
        let c = c_name(&s.name);
        let mut members: Vec<_> = s.members.iter().collect();
        members.sort_by(|a, b| a.name.cmp(&b.name));
        let mut dump = String::new();
        for (k, m) in members.iter().enumerate() {
            if k > 0 {
                dump.push_str("printf(\";\"); ");
            }
            dump.push_str(&format!("printf(\"{}=\"); ", m.name));
            c_dump_member(&m.ty, &m.dims, &format!("p->{}", m.name), 0, &mut dump);
            dump.push('\n');
        }
        let lens = length_members(s);
        let mut fill = String::new();
        for m in &s.members {
            if lens.contains(&m.name.as_str()) {
                fill.push_str(&format!(
                    "p->{} = ({})rand_len(g);\n",
                    m.name,
                    c_base_type(&m.ty)
                ));
            } else {
                c_fill_member(&m.ty, &m.dims, &format!("p->{}", m.name), 0, &mut fill);
                fill.push('\n');
            }
        }
        src.push_str(&format!(
            r#"
static void dump_{c}(const {c} *p) {{ (void)p; printf("{{"); {dump} printf("}}"); }}
static void fill_{c}({c} *p, rng_t *g) {{ (void)p; (void)g; {fill} }}
static void rt_{c}(const uint8_t *buf, int len) {{
    {c} msg; memset(&msg, 0, sizeof msg);
    int r = {c}_decode(buf, 0, len, &msg);
    if (r != len) {{ printf("ERR decode returned %d for %d bytes\n", r, len); return; }}
    int size = {c}_encoded_size(&msg);
    uint8_t *out = malloc(size + 1);
    int w = {c}_encode(out, 0, size, &msg);
    printf("OK "); hex_out(out, w); printf(" "); dump_{c}(&msg); printf("\n");
    free(out); {c}_decode_cleanup(&msg);
}}
static void filled_{c}(uint64_t seed) {{
    {c} msg; memset(&msg, 0, sizeof msg);
    rng_t g = {{ seed }};
    fill_{c}(&msg, &g);
    int size = {c}_encoded_size(&msg);
    uint8_t *out = malloc(size + 1);
    int w = {c}_encode(out, 0, size, &msg);
    printf("OK "); hex_out(out, w); printf(" "); dump_{c}(&msg); printf("\n");
    free(out);
}}
"#
        ));
    }
    src.push_str(
        r#"
typedef struct { const char *name; int64_t (*hash)(void); void (*rt)(const uint8_t *, int); void (*fill)(uint64_t); } entry_t;
static const entry_t ENTRIES[] = {
"#,
    );
    for s in schema.structs() {
        let c = c_name(&s.name);
        src.push_str(&format!(
            "    {{ \"{}\", __{c}_get_hash, rt_{c}, filled_{c} }},\n",
            s.name
        ));
    }
    src.push_str(
        r#"};
static const entry_t *find(const char *name) {
    for (size_t i = 0; i < sizeof ENTRIES / sizeof ENTRIES[0]; i++)
        if (!strcmp(ENTRIES[i].name, name)) return &ENTRIES[i];
    return NULL;
}
int main(void) {
    char *line = NULL; size_t cap = 0; char name[256];
    while (getline(&line, &cap, stdin) > 0) {
        if (!strncmp(line, "FP", 2)) {
            for (size_t i = 0; i < sizeof ENTRIES / sizeof ENTRIES[0]; i++)
                printf("%s %016llx\n", ENTRIES[i].name, (unsigned long long)ENTRIES[i].hash());
            printf("END\n");
        } else if (!strncmp(line, "RT ", 3)) {
            int off; sscanf(line + 3, "%255s %n", name, &off);
            const entry_t *e = find(name);
            if (!e) { printf("ERR unknown type %s\n", name); continue; }
            uint8_t *buf = malloc(strlen(line) / 2 + 1);
            int n = unhex(line + 3 + off, buf);
            e->rt(buf, n); free(buf);
        } else if (!strncmp(line, "FILL ", 5)) {
            unsigned long long seed; sscanf(line + 5, "%255s %llu", name, &seed);
            const entry_t *e = find(name);
            if (!e) { printf("ERR unknown type %s\n", name); continue; }
            e->fill(seed);
        }
    }
    free(line);
    return 0;
}
"#,
    );
    src
}

/// The compiled C harness (gcc over lcm-gen's .c files and `lcm/lcm_coretypes.h`; no liblcm).
pub fn c_harness() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        require_tool("gcc", "--version", "Debian package gcc");
        let g = generated();
        let dir = g.root.join("c");
        std::fs::write(dir.join("harness.c"), c_harness_source(schema())).expect("write harness.c");
        let bin = g.root.join("c-harness");
        let mut cmd = Command::new("gcc");
        cmd.args(["-O0", "-w", "-std=gnu99", "-I"])
            .arg(&dir)
            .arg("-o")
            .arg(&bin);
        for s in schema().structs() {
            cmd.arg(dir.join(format!("{}.c", c_name(&s.name))));
        }
        cmd.arg(dir.join("harness.c"));
        run(&mut cmd);
        bin
    })
}

const JAVA_HARNESS: &str = r#"
import java.io.*;
import java.lang.reflect.*;
import java.nio.ByteBuffer;
import java.util.*;
import lcm.lcm.*;
import lcm.spy.LCMTypeDatabase;

/** Finds each message's class by fingerprint, as lcm-spy does, decodes it, re-encodes it and
 *  prints a canonical dump. */
public class Harness {
    public static void main(String[] args) throws Exception {
        LCMTypeDatabase db = new LCMTypeDatabase();
        BufferedReader in = new BufferedReader(new InputStreamReader(System.in));
        String line;
        while ((line = in.readLine()) != null) {
            line = line.trim();
            if (line.isEmpty()) continue;
            byte[] data = unhex(line);
            long fp = ByteBuffer.wrap(data, 0, 8).getLong();
            Class<?> c = db.getClassByFingerprint(fp);
            if (c == null) { System.out.println("RESULT NOCLASS"); continue; }
            try {
                Object o = c.getConstructor(DataInput.class).newInstance(new LCMDataInputStream(data));
                LCMDataOutputStream out = new LCMDataOutputStream();
                ((LCMEncodable) o).encode(out);
                System.out.println("RESULT OK " + c.getName() + " " + hex(out.toByteArray()) + " " + dump(o));
            } catch (InvocationTargetException e) {
                System.out.println("RESULT ERR " + e.getCause());
            }
        }
    }

    static byte[] unhex(String s) {
        byte[] b = new byte[s.length() / 2];
        for (int i = 0; i < b.length; i++) b[i] = (byte) Integer.parseInt(s.substring(2 * i, 2 * i + 2), 16);
        return b;
    }

    static String hex(byte[] b) {
        StringBuilder sb = new StringBuilder();
        for (byte x : b) sb.append(String.format("%02x", x & 0xff));
        return sb.toString();
    }

    static String dump(Object o) throws Exception {
        List<Field> fields = new ArrayList<>();
        for (Field f : o.getClass().getFields()) if (!Modifier.isStatic(f.getModifiers())) fields.add(f);
        fields.sort(Comparator.comparing(Field::getName));
        StringBuilder sb = new StringBuilder("{");
        for (int i = 0; i < fields.size(); i++) {
            if (i > 0) sb.append(';');
            Field f = fields.get(i);
            sb.append(f.getName()).append('=').append(value(f.get(o), f.getType()));
        }
        return sb.append('}').toString();
    }

    static String value(Object v, Class<?> t) throws Exception {
        if (t.isArray()) {
            StringBuilder sb = new StringBuilder("[");
            int n = Array.getLength(v);
            for (int i = 0; i < n; i++) {
                if (i > 0) sb.append(',');
                sb.append(value(Array.get(v, i), t.getComponentType()));
            }
            return sb.append(']').toString();
        }
        if (t == byte.class) return String.format("i%02x", ((Byte) v) & 0xff);
        if (t == short.class) return String.format("i%04x", ((Short) v) & 0xffff);
        if (t == int.class) return String.format("i%08x", (Integer) v);
        if (t == long.class) return String.format("i%016x", (Long) v);
        if (t == float.class) return String.format("f%08x", Float.floatToRawIntBits((Float) v));
        if (t == double.class) return String.format("f%016x", Double.doubleToRawLongBits((Double) v));
        if (t == boolean.class) return ((Boolean) v) ? "T" : "F";
        if (t == String.class) {
            StringBuilder sb = new StringBuilder("s");
            for (char ch : ((String) v).toCharArray()) sb.append(String.format("%02x", ch & 0xff));
            return sb.toString();
        }
        return dump(v);
    }
}
"#;

/// A jar of lcm-gen's Java classes and the harness, compiled once.
pub fn java_jar() -> &'static Path {
    static CLASSES: OnceLock<PathBuf> = OnceLock::new();
    CLASSES.get_or_init(|| {
        require_tool("javac", "-version", "Debian package default-jdk-headless");
        require_tool("java", "-version", "Debian package default-jdk-headless");
        assert!(
            Path::new(LCM_JAR).is_file(),
            "this test needs {LCM_JAR} (Debian package liblcm-java)"
        );
        let g = generated();
        let src = g.root.join("java");
        std::fs::write(src.join("Harness.java"), JAVA_HARNESS).expect("write Harness.java");
        let classes = g.root.join("java-classes");
        let mut cmd = Command::new("javac");
        cmd.args(["-nowarn", "-encoding", "UTF-8", "-cp", LCM_JAR, "-d"])
            .arg(&classes);
        cmd.arg(src.join("Harness.java"));
        for s in schema().structs() {
            if JAVA_UNSUPPORTED.contains(&s.name.to_string().as_str()) {
                continue;
            }
            let mut path = src.clone();
            path.extend(s.name.package.as_deref().unwrap_or("lcmtypes").split('.'));
            cmd.arg(path.join(format!("{}.java", s.name.name)));
        }
        run(&mut cmd);
        // lcm 1.3.1's ClassDiscoverer misses classes in nested package folders (fx/sub) but
        // finds them in a jar, which is how lcm-spy is used anyway.
        require_tool("jar", "--version", "Debian package default-jdk-headless");
        let jar = g.root.join("types.jar");
        run(Command::new("jar")
            .arg("cf")
            .arg(&jar)
            .arg("-C")
            .arg(&classes)
            .arg("."));
        jar
    })
}

/// Runs the Java harness on hex-encoded messages, one result line per message.
pub fn java_run(messages: &[String]) -> Vec<String> {
    let jar = java_jar();
    let out = pipe(
        Command::new("java")
            .arg("-Djava.awt.headless=true")
            .arg("-cp")
            .arg(format!("{LCM_JAR}:{}", jar.display()))
            .arg("Harness")
            .env_remove("CLASSPATH"),
        &(messages.join("\n") + "\n"),
    );
    out.lines()
        .filter_map(|l| l.strip_prefix("RESULT ").map(str::to_owned))
        .collect()
}

const PYTHON_HARNESS: &str = r#"
import importlib, json, struct, sys

schema = json.load(open(sys.argv[1]))
classes = {}
for name, t in schema.items():
    module = importlib.import_module(name)
    classes[name] = getattr(module, name.rsplit('.', 1)[-1])
by_fp = {cls._get_packed_fingerprint(): name for name, cls in classes.items()}

def norm(v, t, nd):
    # lcm-gen 1.3.1 decodes boolean arrays with map() (a list in Python 2, an iterator in 3);
    # lists make the decoded object encodable again.
    if nd > 0:
        return [norm(x, t, nd - 1) for x in v]
    if t.startswith('struct:'):
        norm_struct(v, t[7:])
    return v

def norm_struct(o, name):
    for m, t, nd in schema[name]['members']:
        setattr(o, m, norm(getattr(o, m), t, nd))

def value(v, t, nd):
    if nd > 0:
        return '[' + ','.join(value(x, t, nd - 1) for x in v) + ']'
    if t in ('int8_t', 'byte'): return 'i%02x' % (v & 0xff)
    if t == 'int16_t': return 'i%04x' % (v & 0xffff)
    if t == 'int32_t': return 'i%08x' % (v & 0xffffffff)
    if t == 'int64_t': return 'i%016x' % (v & 0xffffffffffffffff)
    if t == 'float': return 'f' + struct.pack('>f', v).hex()
    if t == 'double': return 'f' + struct.pack('>d', v).hex()
    if t == 'boolean': return 'T' if v else 'F'
    if t == 'string': return 's' + v.encode('utf-8').hex()
    return dump(v, t[7:])

def dump(o, name):
    members = sorted(schema[name]['members'])
    return '{' + ';'.join('%s=%s' % (m, value(getattr(o, m), t, nd)) for m, t, nd in members) + '}'

for line in sys.stdin:
    words = line.split()
    if not words:
        continue
    if words[0] == 'FP':
        for name, cls in classes.items():
            print(name, cls._get_packed_fingerprint().hex())
        print('END')
    elif words[0] == 'CONST':
        for name, t in schema.items():
            for c, ty in t['constants']:
                v = getattr(classes[name], c)
                # lcm-gen writes the value as written: `F = 1` is an int in Python.
                text = ('f' + struct.pack('>d', float(v)).hex()) if ty in ('float', 'double') else ('i%d' % v)
                print(name, c, text)
        print('END')
    elif words[0] == 'RT':
        data = bytes.fromhex(words[1])
        name = by_fp.get(data[:8])
        if name is None:
            print('RESULT NOCLASS')
            continue
        try:
            o = classes[name].decode(data)
            norm_struct(o, name)
            print('RESULT OK', name, o.encode().hex(), dump(o, name))
        except Exception as e:
            print('RESULT ERR', repr(e).replace('\n', ' '))
"#;

fn python_schema_json(schema: &Schema) -> String {
    let mut types = Vec::new();
    for s in schema.structs() {
        let members: Vec<String> = s
            .members
            .iter()
            .map(|m| {
                let t = match &m.ty {
                    MemberType::Primitive(p) => p.lcm_name().to_owned(),
                    MemberType::Struct(t) => format!("struct:{t}"),
                };
                format!("[\"{}\", \"{t}\", {}]", m.name, m.dims.len())
            })
            .collect();
        let constants: Vec<String> = s
            .constants
            .iter()
            .map(|c| format!("[\"{}\", \"{}\"]", c.name, c.ty.lcm_name()))
            .collect();
        types.push(format!(
            "\"{}\": {{\"members\": [{}], \"constants\": [{}]}}",
            s.name,
            members.join(", "),
            constants.join(", ")
        ));
    }
    format!("{{{}}}\n", types.join(",\n"))
}

/// Runs the Python harness (lcm-gen's plain Python 3 classes, no LCM bindings needed).
pub fn python_run(input: &str) -> String {
    require_tool("python3", "--version", "Python 3");
    let dir = generated().root.join("py");
    static WRITTEN: OnceLock<()> = OnceLock::new();
    WRITTEN.get_or_init(|| {
        std::fs::write(dir.join("harness.py"), PYTHON_HARNESS).expect("write harness.py");
        std::fs::write(dir.join("schema.json"), python_schema_json(schema()))
            .expect("write schema.json");
    });
    pipe(
        Command::new("python3")
            .arg("harness.py")
            .arg("schema.json")
            .current_dir(&dir)
            .env("PYTHONDONTWRITEBYTECODE", "1"),
        input,
    )
}
