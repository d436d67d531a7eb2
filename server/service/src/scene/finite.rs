//! The state snapshot's float check: [`check_finite`] walks a value through serde and refuses
//! the first NaN or infinity with the path of its field. JSON has no spelling for them
//! (`serde_json` writes `null`, which reads back as an error), so a snapshot holding one
//! could not be restored; values are checked at acceptance, and this check makes sure no
//! such snapshot is ever written.

use serde::ser::{self, Serialize};

/// A float the state snapshot cannot hold.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub(crate) enum SnapshotError {
    /// A NaN or infinite float at `path` (fields and indices from the snapshot's root). To
    /// fix: find what accepted the value; every number is range-checked at acceptance.
    #[error("state snapshot not written: {value} at {path} (JSON cannot hold it)")]
    NonFinite {
        /// Where: `runner.world.characters[3].world.translation[0]`.
        path: String,
        /// `NaN`, `inf` or `-inf`.
        value: String,
    },
    /// A value serde could not walk (its `Serialize` failed).
    #[error("state snapshot not written: {0}")]
    Serialize(String),
}

impl ser::Error for SnapshotError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        SnapshotError::Serialize(msg.to_string())
    }
}

/// Refuses `value` if any float in it is NaN or infinite.
///
/// # Errors
/// [`SnapshotError::NonFinite`] naming the first such field.
pub(crate) fn check_finite<T: Serialize + ?Sized>(value: &T) -> Result<(), SnapshotError> {
    let mut c = Check { path: Vec::new() };
    value.serialize(&mut c)
}

/// The walk's position: one entry per field name or sequence index.
struct Check {
    path: Vec<String>,
}

impl Check {
    fn float(&self, v: f64) -> Result<(), SnapshotError> {
        if v.is_finite() {
            return Ok(());
        }
        let mut path = String::new();
        for p in &self.path {
            if p.starts_with('[') || path.is_empty() {
                path.push_str(p);
            } else {
                path.push('.');
                path.push_str(p);
            }
        }
        Err(SnapshotError::NonFinite {
            path: if path.is_empty() {
                "the root".into()
            } else {
                path
            },
            value: format!("{v}"),
        })
    }

    /// Walks `value` as the child `name` of the current position.
    fn child<T: Serialize + ?Sized>(
        &mut self,
        name: String,
        value: &T,
    ) -> Result<(), SnapshotError> {
        self.path.push(name);
        let r = value.serialize(&mut *self);
        self.path.pop();
        r
    }
}

/// Scalars other than floats pass; floats are checked; compounds walk their children.
macro_rules! pass {
    ($($name:ident: $ty:ty),* $(,)?) => {
        $(fn $name(self, _: $ty) -> Result<(), SnapshotError> { Ok(()) })*
    };
}

impl<'a> ser::Serializer for &'a mut Check {
    type Ok = ();
    type Error = SnapshotError;
    type SerializeSeq = Seq<'a>;
    type SerializeTuple = Seq<'a>;
    type SerializeTupleStruct = Seq<'a>;
    type SerializeTupleVariant = Seq<'a>;
    type SerializeMap = Seq<'a>;
    type SerializeStruct = &'a mut Check;
    type SerializeStructVariant = &'a mut Check;

    pass! {
        serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_i128: i128, serialize_u8: u8, serialize_u16: u16,
        serialize_u32: u32, serialize_u64: u64, serialize_u128: u128, serialize_char: char,
        serialize_str: &str, serialize_bytes: &[u8],
    }

    fn serialize_f32(self, v: f32) -> Result<(), SnapshotError> {
        self.float(f64::from(v))
    }

    fn serialize_f64(self, v: f64) -> Result<(), SnapshotError> {
        self.float(v)
    }

    fn serialize_none(self) -> Result<(), SnapshotError> {
        Ok(())
    }

    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> Result<(), SnapshotError> {
        value.serialize(self)
    }

    fn serialize_unit(self) -> Result<(), SnapshotError> {
        Ok(())
    }

    fn serialize_unit_struct(self, _: &'static str) -> Result<(), SnapshotError> {
        Ok(())
    }

    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<(), SnapshotError> {
        Ok(())
    }

    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<(), SnapshotError> {
        value.serialize(self)
    }

    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<(), SnapshotError> {
        self.child(variant.to_owned(), value)
    }

    fn serialize_seq(self, _: Option<usize>) -> Result<Seq<'a>, SnapshotError> {
        Ok(Seq { check: self, i: 0 })
    }

    fn serialize_tuple(self, _: usize) -> Result<Seq<'a>, SnapshotError> {
        Ok(Seq { check: self, i: 0 })
    }

    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Seq<'a>, SnapshotError> {
        Ok(Seq { check: self, i: 0 })
    }

    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Seq<'a>, SnapshotError> {
        Ok(Seq { check: self, i: 0 })
    }

    fn serialize_map(self, _: Option<usize>) -> Result<Seq<'a>, SnapshotError> {
        Ok(Seq { check: self, i: 0 })
    }

    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, SnapshotError> {
        Ok(self)
    }

    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, SnapshotError> {
        Ok(self)
    }
}

/// A sequence, tuple or map being walked: its elements are named by index (a map's keys and
/// values alike, two indices per entry).
pub(crate) struct Seq<'a> {
    check: &'a mut Check,
    i: usize,
}

impl Seq<'_> {
    fn element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), SnapshotError> {
        let name = format!("[{}]", self.i);
        self.i += 1;
        self.check.child(name, value)
    }
}

/// The sequence-like compounds walk their elements in order.
macro_rules! elements {
    ($($trait:ident :: $method:ident),* $(,)?) => {
        $(impl ser::$trait for Seq<'_> {
            type Ok = ();
            type Error = SnapshotError;
            fn $method<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), SnapshotError> {
                self.element(value)
            }
            fn end(self) -> Result<(), SnapshotError> {
                Ok(())
            }
        })*
    };
}

elements! {
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field,
}

impl ser::SerializeMap for Seq<'_> {
    type Ok = ();
    type Error = SnapshotError;

    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result<(), SnapshotError> {
        self.element(key)
    }

    fn serialize_value<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), SnapshotError> {
        self.element(value)
    }

    fn end(self) -> Result<(), SnapshotError> {
        Ok(())
    }
}

impl ser::SerializeStruct for &mut Check {
    type Ok = ();
    type Error = SnapshotError;

    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), SnapshotError> {
        self.child(key.to_owned(), value)
    }

    fn end(self) -> Result<(), SnapshotError> {
        Ok(())
    }
}

impl ser::SerializeStructVariant for &mut Check {
    type Ok = ();
    type Error = SnapshotError;

    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), SnapshotError> {
        self.child(key.to_owned(), value)
    }

    fn end(self) -> Result<(), SnapshotError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize)]
    struct Character {
        name: String,
        world: [f32; 3],
        weights: Vec<Option<f64>>,
    }

    #[derive(serde::Serialize)]
    struct Saved {
        tick: u64,
        characters: Vec<Character>,
    }

    fn saved(x: f32, w: f64) -> Saved {
        Saved {
            tick: 9,
            characters: vec![
                Character {
                    name: "a".into(),
                    world: [0.0, 1.0, 2.0],
                    weights: vec![None],
                },
                Character {
                    name: "b".into(),
                    world: [x, 0.0, 0.0],
                    weights: vec![Some(0.5), Some(w)],
                },
            ],
        }
    }

    #[test]
    fn finite_values_pass_the_snapshot_check() {
        assert_eq!(check_finite(&saved(1e30, -3.0)), Ok(()));
    }

    #[test]
    fn a_nan_or_infinity_is_refused_naming_its_field() {
        let e = check_finite(&saved(f32::NAN, 0.0)).unwrap_err();
        assert_eq!(
            e,
            SnapshotError::NonFinite {
                path: "characters[1].world[0]".into(),
                value: "NaN".into()
            }
        );
        let e = check_finite(&saved(0.0, f64::NEG_INFINITY)).unwrap_err();
        assert!(
            e.to_string().contains("-inf at characters[1].weights[1]"),
            "{e}"
        );
    }

    #[test]
    fn regression_nan_written_as_json_null_does_not_read_back() {
        // What the check prevents: serde_json writes NaN as null, and null is no f32.
        let bytes = serde_json::to_vec(&[f32::NAN]).unwrap();
        assert_eq!(bytes, b"[null]");
        assert!(serde_json::from_slice::<Vec<f32>>(&bytes).is_err());
        assert!(check_finite(&[f32::NAN]).is_err());
    }
}
