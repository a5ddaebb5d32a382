//! The parsed form of `.lcm` files: structs, members, dimensions and constants.

use std::fmt;

/// A place in a source file: 1-based line and column (columns count characters).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Location {
    pub file: String,
    pub line: u32,
    pub column: u32,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.file, self.line, self.column)
    }
}

/// The primitive types of the LCM type language.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Primitive {
    Int8,
    Int16,
    Int32,
    Int64,
    Float,
    Double,
    String,
    Boolean,
    Byte,
}

impl Primitive {
    pub const ALL: [Primitive; 9] = [
        Primitive::Int8,
        Primitive::Int16,
        Primitive::Int32,
        Primitive::Int64,
        Primitive::Float,
        Primitive::Double,
        Primitive::String,
        Primitive::Boolean,
        Primitive::Byte,
    ];

    /// The keyword as written in `.lcm` files (and hashed into fingerprints).
    pub fn lcm_name(self) -> &'static str {
        match self {
            Primitive::Int8 => "int8_t",
            Primitive::Int16 => "int16_t",
            Primitive::Int32 => "int32_t",
            Primitive::Int64 => "int64_t",
            Primitive::Float => "float",
            Primitive::Double => "double",
            Primitive::String => "string",
            Primitive::Boolean => "boolean",
            Primitive::Byte => "byte",
        }
    }

    pub fn from_lcm_name(name: &str) -> Option<Primitive> {
        Primitive::ALL.into_iter().find(|p| p.lcm_name() == name)
    }

    /// Types lcm-gen accepts as array sizes (`byte` is not one of them).
    pub fn is_integer(self) -> bool {
        matches!(
            self,
            Primitive::Int8 | Primitive::Int16 | Primitive::Int32 | Primitive::Int64
        )
    }

    /// Types lcm-gen accepts for constants.
    pub fn is_const_type(self) -> bool {
        self.is_integer() || matches!(self, Primitive::Float | Primitive::Double)
    }

    /// Encoded size, `None` for `string` (variable).
    pub fn wire_size(self) -> Option<usize> {
        match self {
            Primitive::Int8 | Primitive::Boolean | Primitive::Byte => Some(1),
            Primitive::Int16 => Some(2),
            Primitive::Int32 | Primitive::Float => Some(4),
            Primitive::Int64 | Primitive::Double => Some(8),
            Primitive::String => None,
        }
    }

    /// Smallest encoded size (an empty string is 5 bytes).
    pub fn min_wire_size(self) -> usize {
        self.wire_size().unwrap_or(5)
    }
}

/// A type name: `package.name`, or `name` alone for types declared without a package.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TypeName {
    /// Dotted package (`a.b`), `None` when the type has no package.
    pub package: Option<String>,
    /// The name as declared, e.g. `arm_status_t`.
    pub name: String,
}

impl TypeName {
    /// Splits a possibly qualified name at its last dot.
    pub fn parse(full: &str) -> TypeName {
        match full.rsplit_once('.') {
            Some((package, name)) => TypeName {
                package: Some(package.to_owned()),
                name: name.to_owned(),
            },
            None => TypeName {
                package: None,
                name: full.to_owned(),
            },
        }
    }

    /// Package components, outermost first (empty without a package).
    pub fn package_path(&self) -> Vec<&str> {
        self.package
            .as_deref()
            .map(|p| p.split('.').collect())
            .unwrap_or_default()
    }
}

impl fmt::Display for TypeName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.package {
            Some(p) => write!(f, "{p}.{}", self.name),
            None => f.write_str(&self.name),
        }
    }
}

/// The element type of a member.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MemberType {
    Primitive(Primitive),
    /// Another struct, fully qualified (bare names resolve to the declaring file's package).
    Struct(TypeName),
}

/// One array dimension.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dimension {
    /// `[3]`: `token` is the size as written (it is hashed as written, e.g. `0x3`).
    Fixed { size: usize, token: String },
    /// `[n]`: the name of an integer member declared earlier in the same struct.
    Variable { member: String },
}

impl Dimension {
    /// The size token as written, which the fingerprint hashes.
    pub fn token(&self) -> &str {
        match self {
            Dimension::Fixed { token, .. } => token,
            Dimension::Variable { member } => member,
        }
    }
}

/// A data member (one name of a declaration like `double x, y[3];`).
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    pub name: String,
    pub ty: MemberType,
    /// Outermost first: `double j[6][n]` has `[Fixed 6, Variable n]`.
    pub dims: Vec<Dimension>,
    /// Where the member's name is.
    pub location: Location,
    /// Where the member's type is.
    pub type_location: Location,
    /// Comments attached to the declaration (the lines before it, or the rest of its line).
    pub doc: Vec<String>,
}

/// The value of a constant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConstValue {
    Int(i64),
    Float(f64),
}

/// `const int32_t NAME = value;`: neither on the wire nor hashed.
#[derive(Debug, Clone, PartialEq)]
pub struct Constant {
    pub name: String,
    pub ty: Primitive,
    pub value: ConstValue,
    /// The value as written.
    pub token: String,
    pub location: Location,
    pub doc: Vec<String>,
}

/// A `struct` declaration.
#[derive(Debug, Clone, PartialEq)]
pub struct Struct {
    pub name: TypeName,
    pub members: Vec<Member>,
    pub constants: Vec<Constant>,
    /// Where the struct's name is.
    pub location: Location,
    pub doc: Vec<String>,
}

impl Struct {
    pub fn member(&self, name: &str) -> Option<&Member> {
        self.members.iter().find(|m| m.name == name)
    }
}
